"""CLI subcommands: one module each, with `add_subparser(subparsers)` (see clutch_ilc.cli)."""
