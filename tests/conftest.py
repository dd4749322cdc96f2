"""Shared test setup: the helper modules are imported by name, so their folders go on ``sys.path`` here, once,
before pytest imports any test module:

* ``tests/``: ``colmap_helpers``, ``reconstruct_helpers``, ``oracles``, ``pose_oracles``;
* ``sample_data/``: ``make_sample`` (the sample project generator);
* ``cli/`` (at the end), only when the CLI package ``certinit_cli`` is not installed: its source is tested then.

(The benchmarks, which are not tests, put the folders they need on the path themselves.)
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

for _folder in (ROOT / "sample_data", ROOT / "tests"):
    if str(_folder) not in sys.path:
        sys.path.insert(0, str(_folder))
if importlib.util.find_spec("certinit_cli") is None and str(ROOT / "cli") not in sys.path:
    sys.path.append(str(ROOT / "cli"))
