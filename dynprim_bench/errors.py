"""The named errors the harness raises; the CLIs turn each into one message and exit code 2."""


class BenchmarkError(Exception):
    """Bad input to the benchmark. The message names the file or method and what is wrong."""


class SequenceError(BenchmarkError):
    """A dataset folder that does not load: missing frame, bad time, inconsistent GT, ..."""


class InconsistentTopologyError(BenchmarkError):
    """A mesh sequence whose vertex count or faces change between frames (no CD_d / EMD_d)."""


class PredictionError(BenchmarkError):
    """A method's answer with the wrong shape, NaN or Inf."""


class UnknownMethodError(BenchmarkError):
    pass


class NotApplicable(Exception):
    """Raised by a method for a question it cannot answer; the metric is reported as n/a."""
