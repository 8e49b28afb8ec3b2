"""`clutch-ilc bench`: run the performance benchmarks of `clutch_ilc.benchmarks`."""
from __future__ import annotations

import argparse
import json


def add_subparser(sub) -> None:
    p = sub.add_parser(
        "bench", help="measure the speed of the compiled kernels",
        description="Run the performance benchmarks (median wall times) and print a table, "
                    "or with --json one JSON object {key: {variant: value}}.",
    )
    p.add_argument("--json", action="store_true",
                   help="print the results as one JSON object instead of a table")
    p.add_argument("--target", action="store_true",
                   help="measure the C kernels on the Cortex-M4F under QEMU instead (instructions per "
                        "tick and per update, flash, RAM, stack; see docs/target.md)")
    p.set_defaults(func=run)


def _table(results: dict[str, dict]) -> str:
    lines = []
    for key, values in results.items():
        lines.append(key)
        for variant, value in values.items():
            lines.append(f"  {variant:<18} {value:>14,.0f}" if isinstance(value, (int, float))
                         else f"  {variant:<18} {value!s:>14}")
        if {"compiled", "oracle"} <= values.keys() and values["compiled"] > 0:
            lines.append(f"  {'oracle/compiled':<18} {values['oracle'] / values['compiled']:>11,.0f} x")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.target:
        from clutch_ilc import bench_target

        results = bench_target.run_bench()
        print(json.dumps(results, indent=2) if args.json else bench_target.table(results))
        return 0
    from clutch_ilc import benchmarks

    results = benchmarks.run_all()
    print(json.dumps(results, indent=2) if args.json else _table(results))
    return 0
