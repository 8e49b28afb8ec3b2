"""The run configuration: the TOML schema and its defaults (`loader`,
`defaults.toml`), the run's own settings (`learning_settings`), and the plant
built from it (`factory`)."""
from clutch_ilc.config.loader import Config, load_config

__all__ = ["Config", "load_config"]
