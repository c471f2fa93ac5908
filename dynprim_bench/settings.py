"""A nested configuration dict as flat `section.key` settings (pandas.json_normalize), so that two
configurations can be compared setting by setting."""
from __future__ import annotations

import pandas as pd


def flat_settings(config: dict) -> dict:
    """{"train": {"seed": 0}, "preset": "cpu"} -> {"train.seed": 0, "preset": "cpu"}."""
    return pd.json_normalize(config, sep=".").iloc[0].to_dict() if config else {}
