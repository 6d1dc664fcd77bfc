"""Real logged clicks: the Open Bandit Dataset (ZOZOTOWN fashion e-commerce, CC BY 4.0).

Saito, Aihara, Matsutani and Narita, *Open Bandit Dataset and Pipeline* (NeurIPS 2021 datasets).
The PyPI package `obp` ships a 10,000-round sample of each campaign (all, men, women) under each
behaviour policy (uniform random, Bernoulli Thompson sampling) as CSV files in its package
folder, `obp/dataset/obd/{random,bts}/{campaign}/{campaign}.csv` and `item_context.csv`. This
module reads those files itself; it never imports obp (`pip install --no-deps obp` brings just the
files), or reads the same layout from `path` (the full dataset unpacks to it too).

The raw columns are an unnamed index, `timestamp`, `item_id`, `position` (1 to 3: the slot of the
recommendation on the page), `click`, `propensity_score`, `user_feature_0` to `user_feature_3`
(hashed categories) and `user-item_affinity_0` to `user-item_affinity_{A-1}` (one per item).
`item_context.csv` has `item_id` and `item_feature_0` (numeric) to `item_feature_3` (hashed).
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import pandas as pd

from qlearn.errors import QlearnError
from qlearn.runs.safe_files import read_csv

CAMPAIGNS = ("all", "men", "women")
BEHAVIOR_POLICIES = ("random", "bts")
USER_FEATURES = [f"user_feature_{i}" for i in range(4)]


@dataclass(frozen=True)
class BanditData:
    """A tidy log and what it is: one row per impression, columns as `offline.validate_log` wants.

    frame columns: round, timestamp, action (item_id), position, reward (click), propensity,
    user_feature_0..3 (categories), user_item_affinity_0..A-1. `feature_columns` are the context
    columns the offline estimators use by default (user features and position).
    """

    frame: pd.DataFrame
    n_actions: int
    n_rounds: int
    behavior_policy: str
    campaign: str
    feature_columns: list[str]
    items: pd.DataFrame = field(repr=False)
    source: str = ""


def obp_folder() -> Optional[Path]:
    """The installed obp package's `dataset/obd` folder, found without importing obp."""
    spec = importlib.util.find_spec("obp")
    if spec is None or not spec.submodule_search_locations:
        return None
    for location in spec.submodule_search_locations:
        folder = Path(location) / "dataset" / "obd"
        if folder.is_dir():
            return folder
    return None


def _find(path: Optional[Path], behavior_policy: str, campaign: str) -> Path:
    hint = "install the sample with `pip install --no-deps obp` or give the dataset folder as path"
    root = Path(path) if path is not None else obp_folder()
    if root is None:
        raise QlearnError(f"The Open Bandit Dataset was not found: obp is not installed; {hint}.")
    for candidate in (root, root / "obd", root / "open_bandit_dataset"):
        folder = candidate / behavior_policy / campaign
        if (folder / f"{campaign}.csv").is_file():
            return folder
    raise QlearnError(f"The Open Bandit Dataset has no {behavior_policy}/{campaign}/{campaign}.csv under {root}; {hint}.")


def open_bandit(campaign: str = "all", behavior_policy: str = "random", path: Optional[str | Path] = None) -> BanditData:
    """The Open Bandit Dataset log of one campaign under one behaviour policy, as a tidy frame."""
    if campaign not in CAMPAIGNS:
        raise QlearnError(f"campaign {campaign!r} is not one of {', '.join(CAMPAIGNS)}.")
    if behavior_policy not in BEHAVIOR_POLICIES:
        raise QlearnError(f"behavior_policy {behavior_policy!r} is not one of {', '.join(BEHAVIOR_POLICIES)} "
                          f"(uniform random or Bernoulli Thompson sampling).")
    folder = _find(path, behavior_policy, campaign)
    needed = ["timestamp", "item_id", "position", "click", "propensity_score", *USER_FEATURES]
    raw = read_csv(folder / f"{campaign}.csv", columns=needed, what="Open Bandit Dataset log", index_col=0,
                   numeric=["item_id", "position", "click", "propensity_score"])
    affinity = [c for c in raw.columns if c.startswith("user-item_affinity_")]
    frame = pd.DataFrame({
        "round": range(len(raw)),
        "timestamp": pd.to_datetime(raw["timestamp"], utc=True),
        "action": raw["item_id"].astype(int).to_numpy(),
        "position": raw["position"].astype(int).to_numpy(),
        "reward": raw["click"].astype(int).to_numpy(),
        "propensity": raw["propensity_score"].astype(float).to_numpy(),
    })
    for column in USER_FEATURES:
        frame[column] = raw[column].astype("category").to_numpy()
    for column in affinity:
        frame[column.replace("-", "_")] = raw[column].to_numpy()
    items_file = folder / "item_context.csv"
    items = (read_csv(items_file, what="Open Bandit Dataset item table", index_col=0) if items_file.is_file()
             else pd.DataFrame({"item_id": []}))
    n_actions = max(int(frame["action"].max()) + 1, len(items), len(affinity))
    return BanditData(frame=frame, n_actions=n_actions, n_rounds=len(frame), behavior_policy=behavior_policy,
                      campaign=campaign, feature_columns=[*USER_FEATURES, "position"], items=items,
                      source=str(folder))


def parse_name(name: str) -> tuple[str, str]:
    """`obd:random/all` (or `obd:bts/men`, `obd:women`) as (behavior_policy, campaign)."""
    body = name.split(":", 1)[1] if ":" in name else name
    parts = [part for part in body.replace("\\", "/").split("/") if part]
    if len(parts) == 1:
        parts = ["random", parts[0]] if parts[0] in CAMPAIGNS else [parts[0], "all"]
    if len(parts) != 2 or parts[0] not in BEHAVIOR_POLICIES or parts[1] not in CAMPAIGNS:
        raise QlearnError(f"{name!r} is not an Open Bandit Dataset name; use obd:POLICY/CAMPAIGN with POLICY "
                          f"random or bts and CAMPAIGN all, men or women, e.g. obd:random/all.")
    return parts[0], parts[1]
