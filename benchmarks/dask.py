#!/usr/bin/env python
"""certify on a Dask LocalCluster vs the local thread pool, in one run (issue 14; not a test).

On a generated project (sample_data/make_sample.py, 64 images = 2016 verified pairs by default) it measures:

* pairs per second of ``certify_project`` locally (thread pool, ``--local-workers`` threads) and on a
  ``distributed.LocalCluster`` of 1, 2, … worker processes (1 thread each), every run writing to its own copy of
  the database; the certificates of every run are checked against the local run's (status, bounds, cubes);
* the per-task overhead of Dask here: empty tasks (``certinit.runner.cluster.run_batch([])``) kept in flight like the
  runner does, their sequential round trip, and tasks that carry the bearings of N pairs but do no work;
* the bearing payload of a pair (pickled job) and of its result, in bytes;
* the client's own work per pair: reading the correspondences and computing bearings, and writing results
  (``certinit.colmap.writer.write_batch`` in batches of 32) — the serial part every cluster run shares.

Usage:  python benchmarks/dask.py [--images 64] [--points 30] [--gap 0.05] [--workers 1,2] [--json FILE]
"""

from __future__ import annotations

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
# This file is named dask.py: its folder must not shadow the dask package that distributed imports.
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != HERE]

import argparse  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import pickle  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(HERE).resolve().parents[0]
sys.path.insert(0, str(ROOT / "sample_data"))


def touch(pc) -> int:
    """A job that carries a pair's bearings and does no work (task-overhead measurement)."""
    return int(pc.rays1.shape[0])


def pair_ids_of(db: str):
    from certinit.colmap.reader import read_project
    from certinit.colmap.pairs import select_pairs
    return select_pairs(read_project(db), min_inliers=15).pair_ids


def prepare(db: str, settings, pair_ids):
    """(project, jobs [(pid, partial)], seconds per pair of the client's preparation)."""
    from certinit.colmap.reader import BearingCache, pair_correspondences, read_project
    from certinit.runner.pair import certify_pair, pair_focal_px
    project = read_project(db)
    cache = BearingCache(project, tol_px=settings.tol_px)
    t0 = time.perf_counter()
    jobs = []
    for pid in pair_ids:
        pc = pair_correspondences(project, pid, cache, source=settings.source)
        f = pair_focal_px(project, pc.image_id1, pc.image_id2)
        jobs.append((pid, functools.partial(certify_pair, pc, settings, focal_px=f, threads=1)))
    return project, jobs, (time.perf_counter() - t0) / max(1, len(pair_ids))


def certify(db: str, settings, pair_ids, **kw):
    from certinit.runner.project import certify_project
    t0 = time.perf_counter()
    res = certify_project(db, settings=settings, pairs=[divmod(p, 2147483647) for p in pair_ids], **kw)
    return res, time.perf_counter() - t0


def same_certificates(a, b) -> bool:
    key = lambda r: (r.status, r.upper_bound_rad, r.lower_bound_rad, r.cubes, r.region_pinned)  # noqa: E731
    ka, kb = {r.pair_id: key(r) for r in a.results}, {r.pair_id: key(r) for r in b.results}
    return ka == kb


def in_flight_rate(client, payloads, in_flight: int) -> float:
    """Seconds per task when ``payloads`` (lists of jobs) run as tasks, ``in_flight`` at a time."""
    import distributed
    from certinit.runner.cluster import run_batch
    ac = distributed.as_completed(loop=client.loop)
    it = iter(payloads)
    n = 0
    t0 = time.perf_counter()
    for _ in range(in_flight):
        p = next(it, None)
        if p is not None:
            ac.add(client.submit(run_batch, p, pure=False))
    for fut in ac:
        fut.result()
        n += 1
        p = next(it, None)
        if p is not None:
            ac.add(client.submit(run_batch, p, pure=False))
    return (time.perf_counter() - t0) / max(1, n)


def round_trip(client, n: int = 50) -> float:
    from certinit.runner.cluster import run_batch
    t0 = time.perf_counter()
    for _ in range(n):
        client.submit(run_batch, [], pure=False).result()
    return (time.perf_counter() - t0) / n


def write_back_rate(db: str, project, settings, results) -> float:
    """Pairs per second of the client's write-back alone (write_batch, batches of 32, a fresh copy)."""
    from certinit.colmap import writer as dbw
    from certinit.runner.certificate_row import to_write
    _, hashes = dbw.read_state(db)
    writes = [to_write(project, r, settings, hashes.get(r.pair_id)) for r in results]
    t0 = time.perf_counter()
    for i in range(0, len(writes), 32):
        dbw.write_batch(db, writes[i:i + 32])
    return len(writes) / (time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=64, help="images of the generated project (64: 2016 pairs)")
    ap.add_argument("--points", type=int, default=30, help="3-D points (inliers per pair ~ 0.9 x this)")
    ap.add_argument("--gap", type=float, default=0.05)
    ap.add_argument("--workers", default="1,2", help="worker processes of the LocalClusters, comma-separated")
    ap.add_argument("--local-workers", type=int, default=2, help="threads of the local run")
    ap.add_argument("--max-pairs", type=int, default=0, help="certify only this many pairs (0 = all)")
    ap.add_argument("--json", default=None, help="write the numbers as JSON to this file")
    a = ap.parse_args(argv)
    import logging

    import distributed
    import pycolmap
    from make_sample import make_project

    from certinit.runner.pair import CertifySettings
    pycolmap.logging.minloglevel = 2
    logging.basicConfig(level=logging.WARNING)
    for name in ("distributed", "distributed.nanny", "distributed.scheduler", "distributed.worker"):
        logging.getLogger(name).setLevel(logging.ERROR)
    settings = CertifySettings(gap_tol=a.gap, write="all")
    out: dict = {"cpus": os.cpu_count(), "load_average_at_start": os.getloadavg()[0], "settings": settings.as_dict()}
    tmp = tempfile.mkdtemp(prefix="certinit_dask_bench_")
    try:
        rigs = 4
        frames = -(-a.images // rigs)
        src = make_project(os.path.join(tmp, "gen"), rigs=rigs, frames=frames, points=a.points, seed=7,
                           write_gt=False)
        pair_ids = pair_ids_of(src)
        if a.max_pairs:
            pair_ids = pair_ids[: a.max_pairs]
        copy = lambda name: shutil.copyfile(src, os.path.join(tmp, name + ".db"))  # noqa: E731
        project, jobs, prep_s = prepare(src, settings, pair_ids)
        n = len(pair_ids)
        job_bytes = [len(pickle.dumps(w)) for _, w in jobs]
        corr = [w.args[0].num_used for _, w in jobs]
        out.update(images=rigs * frames, pairs=n, median_correspondences=float(np.median(corr)),
                   client_prepare_s_per_pair=prep_s, job_bytes_per_pair=float(np.mean(job_bytes)))
        print(f"project: {rigs * frames} images, {n} pairs, median {np.median(corr):.0f} correspondences; "
              f"{os.cpu_count()} cores, load average {out['load_average_at_start']:.2f}", flush=True)

        local, t_local = certify(copy("local"), settings, pair_ids, workers=a.local_workers)
        res_bytes = [len(pickle.dumps(r)) for r in local.results]
        out.update(result_bytes_per_pair=float(np.mean(res_bytes)),
                   median_pair_s=float(np.median([r.seconds for r in local.results])),
                   mean_pair_s=float(np.mean([r.seconds for r in local.results])))
        runs = [dict(run=f"local, {a.local_workers} threads", processes=0, seconds=t_local, pairs_per_s=n / t_local,
                     same=True)]
        print(f"local ({a.local_workers} threads): {t_local:.1f} s, {n / t_local:.1f} pairs/s; "
              f"pair median {out['median_pair_s'] * 1e3:.0f} ms", flush=True)
        overhead = {}
        for nw in [int(x) for x in a.workers.split(",") if x]:
            with distributed.LocalCluster(n_workers=nw, threads_per_worker=1, processes=True,
                                          dashboard_address=None) as cl, \
                    distributed.Client(cl, set_as_default=False) as client:
                client.wait_for_workers(nw)
                client.run(lambda: __import__("certinit.runner.project"))  # imports paid before the clock starts
                res, t = certify(copy(f"dask{nw}"), settings, pair_ids, client=client)
                same = same_certificates(res, local)
                runs.append(dict(run=f"LocalCluster, {nw} process(es) x 1 thread", processes=nw, seconds=t,
                                 pairs_per_s=n / t, same=same))
                print(f"dask {nw} worker process(es): {t:.1f} s, {n / t:.1f} pairs/s, "
                      f"{t_local / t:.2f}x the local rate; certificates identical: {same}", flush=True)
                if nw == max(int(x) for x in a.workers.split(",") if x):
                    flight = 2 * nw
                    overhead["workers"] = nw
                    overhead["empty_task_s_in_flight"] = in_flight_rate(client, [[] for _ in range(400)], flight)
                    overhead["empty_task_round_trip_s"] = round_trip(client)
                    pcs = [w.args[0] for _, w in jobs]
                    for k in (1, 10, 100):
                        payloads = [[functools.partial(touch, pc) for pc in pcs[i:i + k]]
                                    for i in range(0, min(len(pcs), 200 * k), k)]
                        overhead[f"task_of_{k}_pairs_s"] = in_flight_rate(client, payloads, flight)
                    print("overhead: " + ", ".join(f"{k} {v * 1e3:.2f} ms" if k != "workers" else f"{k} {v}"
                                                   for k, v in overhead.items()), flush=True)
        wb = write_back_rate(copy("writeback"), project, settings, local.results)
        out.update(runs=runs, overhead=overhead, write_back_pairs_per_s=wb)
        print(f"client write-back (write_batch, batches of 32): {wb:.0f} pairs/s; client preparation "
              f"(correspondences + bearings): {1 / prep_s:.0f} pairs/s; payload {out['job_bytes_per_pair']:.0f} B "
              f"per job, {out['result_bytes_per_pair']:.0f} B per result", flush=True)
        print("\n| run | seconds | pairs/s | vs local | certificates identical |\n|---|---|---|---|---|")
        for r in runs:
            print(f"| {r['run']} | {r['seconds']:.1f} | {r['pairs_per_s']:.1f} | "
                  f"{r['pairs_per_s'] / runs[0]['pairs_per_s']:.2f}x | {'yes' if r['same'] else 'NO'} |")
        if a.json:
            with open(a.json, "w", encoding="utf-8") as fh:
                json.dump(out, fh, indent=1)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
