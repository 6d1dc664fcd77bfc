"""The bandit CLI tests share the stand-in strategies of `tests/bandits` (used when a library is missing)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bandits"))
