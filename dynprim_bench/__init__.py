"""DynPrim-Bench: the benchmark harness (sequence loader, metrics, method adapters, CLI, leaderboard)."""

__version__ = "0.1.0"
from .names import SCHEMA_VERSION  # noqa: F401  (one place: names.py)
