"""DynPrim-Bench: the benchmark harness (sequence loader, metrics, method adapters, CLI, leaderboard)."""

__version__ = "0.1.0"
SCHEMA_VERSION = "1.0"
