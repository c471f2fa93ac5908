"""Pure metric functions (arrays in, numbers out). `METRIC_INFO` (kept in dynprim_bench.names)
records direction and units so that the leaderboard never hard-codes them."""

from ..names import METRIC_INFO  # noqa: F401
