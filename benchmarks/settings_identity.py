"""Certificates bit for bit: dump what certify and the certify API return, to compare two builds.

Not a test. Certifies copies of COLMAP databases with the CLI (``certinit certify``, the console script beside this
Python) under several option sets, and a few synthetic problems through the Python API with its defaults, and
writes every certificate row of ``certinit_certificates`` (timing columns left out) and every API result field to
one JSON file. Two builds give the same certificates iff their dumps are equal (``--compare``). Floats are written
by ``repr``, which round-trips exactly.

    python benchmarks/settings_identity.py --out /tmp/before.json
    python benchmarks/settings_identity.py --out /tmp/after.json --compare /tmp/before.json
    python benchmarks/settings_identity.py --quick ...   # only the sample project and the API problems

The projects: ``sample_data/database.db`` (default options, and a set of non-default ones), and each
``--project DIR`` (its ``database.db``): ``--decide-only``, and the default with ``--time-limit 600
--extent-time-limit 600``, so that the extent stage's cube budget, not the clock, ends every pair (the same on a
loaded machine). ``--plain-default`` adds the plain default run (it may differ between runs where the 10 s extent
budget ends a pair on a busy machine: compare those rows with care).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
from typing import Any, Dict, List

import numpy as np

import certinit
from certinit.synthetic import camera_pose_problem, make_problem

SAMPLE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "sample_data", "database.db")
#: columns and fields that hold wall-clock times (they differ between runs of the same build)
TIMING = ("seconds", "created_at", "elapsed")

RUNS = {
    "default": [],
    "decide-only": ["--decide-only"],
    "cube-bound": ["--time-limit", "600", "--extent-time-limit", "600"],
    "options": ["--max-error-px", "2", "--region-factor", "2", "--gap-abs", "1e-7", "--gap-tol", "0.05",
                "--max-rotation-extent-deg", "1", "--max-translation-extent-deg", "5", "--no-extents",
                "--write", "all"],
}


def _cli() -> str:
    exe = os.path.join(os.path.dirname(sys.executable), "certinit")
    return exe if os.path.exists(exe) else shutil.which("certinit") or "certinit"


def certificate_rows(db: str) -> List[Dict[str, Any]]:
    con = sqlite3.connect(db)
    con.row_factory = sqlite3.Row
    try:
        rows = [dict(r) for r in con.execute("SELECT * FROM certinit_certificates ORDER BY pair_id")]
        geoms = {r[0]: r[1:] for r in con.execute(
            "SELECT pair_id, config, rows, hex(data), hex(E), hex(F), hex(qvec), hex(tvec) FROM two_view_geometries")}
    finally:
        con.close()
    out = []
    for r in rows:
        d = {k: v for k, v in r.items() if not any(t in k for t in TIMING)}
        d["two_view_geometry"] = list(geoms.get(r["pair_id"], ()))
        out.append(d)
    return out


def certify_project(db: str, args: List[str], workdir: str) -> Dict[str, Any]:
    copy = os.path.join(workdir, "database.db")
    shutil.copyfile(db, copy)
    for extra in (copy + ".certinit-before",):
        if os.path.exists(extra):
            os.remove(extra)
    p = subprocess.run([_cli(), "certify", copy, "--no-progress", "-q", *args], capture_output=True, text=True)
    rows = certificate_rows(copy)
    os.remove(copy)
    return {"exit_code": p.returncode, "rows": rows}


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, float):
        return repr(v)  # exact; NaN and inf too
    if isinstance(v, (bool, int, str)) or v is None:
        return v
    if hasattr(v, "__dataclass_fields__"):
        return {k: _plain(getattr(v, k)) for k in v.__dataclass_fields__ if not any(t in k for t in TIMING)}
    if hasattr(v, "rotation") and hasattr(v.rotation, "matrix") and hasattr(v, "translation"):  # pycolmap.Rigid3d
        return {"R": _plain(np.asarray(v.rotation.matrix())), "t": _plain(np.asarray(v.translation))}
    if hasattr(v, "name") and hasattr(v, "value"):  # enum
        return v.name
    return repr(v)


def api_results() -> Dict[str, Any]:
    out: Dict[str, Any] = {}
    calls = {
        "sideways-default": (make_problem("sideways", 60, seed=1, fov_deg=60, focal_px=800, noise_px=0.5), {}),
        "forward-tau": (make_problem("forward", 50, seed=2, fov_deg=60, focal_px=800, noise_px=0.5),
                        {"max_error_rad": 4 / 800, "stop_if_ambiguous": True}),
        "360-no-extents": (make_problem("360", 80, seed=3, noise_rad=1e-3), {"bound_extents": False, "gap_tol": 0.05}),
        "sideways-paper": (make_problem("sideways", 40, seed=4, fov_deg=60, focal_px=800, noise_px=0.5),
                           {"mode": "paper", "region_factor": 0}),
        "rotation-tight": (make_problem("pure_rotation", 30, seed=5, fov_deg=60, focal_px=800, noise_px=0.5),
                           {"max_error_rad": 1 / 800, "region_factor": 2.0, "max_rotation_extent_deg": 1.0}),
    }
    for name, (prob, kw) in calls.items():
        cert = certinit.certify_relative_pose(prob.rays1, prob.rays2, threads=1, **kw)
        out["relpose/" + name] = _plain(cert)
    for seed in (0, 1):
        cp = camera_pose_problem(40, seed=seed, outliers=seed)
        out[f"abspose/{seed}"] = _plain(certinit.certify_camera_pose(cp.points3D, cp.rays, threads=1))
    return out


def diff(a: Any, b: Any, path: str = "") -> List[str]:
    if type(a) is not type(b):
        return [f"{path}: {a!r} != {b!r}"]
    if isinstance(a, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}/{k}: only in {'after' if k not in a else 'before'}")
            else:
                out += diff(a[k], b[k], f"{path}/{k}")
        return out
    if isinstance(a, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in diff(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--compare", help="an earlier dump: print every difference, exit 1 if any")
    ap.add_argument("--project", action="append", default=[], help="a project directory holding database.db")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--plain-default", action="store_true", help="also the plain default run of each --project")
    a = ap.parse_args()
    print(f"certinit {certinit.__file__}; CLI {_cli()}", file=sys.stderr)
    dump: Dict[str, Any] = {"api": api_results()}
    with tempfile.TemporaryDirectory() as tmp:
        for run in ("default", "options"):
            dump[f"sample/{run}"] = certify_project(SAMPLE, RUNS[run], tmp)
            print(f"sample/{run}: {len(dump[f'sample/{run}']['rows'])} rows", file=sys.stderr)
        if not a.quick:
            for proj in a.project:
                runs = ["decide-only", "cube-bound"] + (["default"] if a.plain_default else [])
                for run in runs:
                    key = f"{os.path.basename(os.path.normpath(proj))}/{run}"
                    dump[key] = certify_project(os.path.join(proj, "database.db"), RUNS[run], tmp)
                    print(f"{key}: {len(dump[key]['rows'])} rows, exit {dump[key]['exit_code']}", file=sys.stderr)
    with open(a.out, "w") as f:
        json.dump(dump, f, indent=1, sort_keys=True)
    if a.compare:
        with open(a.compare) as f:
            before = json.load(f)
        common = sorted(set(before) & set(dump))
        d = [x for k in common for x in diff(before[k], dump[k], k)]
        for x in d[:200]:
            print(x)
        missing = sorted(set(before) ^ set(dump))
        print(f"{len(common)} runs compared ({', '.join(common)}); {len(d)} differences"
              + (f"; not in both: {missing}" if missing else ""))
        return 1 if d else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
