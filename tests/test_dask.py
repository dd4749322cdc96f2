"""certify on an existing Dask cluster (issue 14): certinit.runner.cluster, certify_project(client=...), the CLI
options.

A LocalCluster of 2 worker processes (1 thread each) certifies the sample project (10 of its pairs, ~0.3 s each): the
certificate rows are the local run's field by field (timings excluded), also with a worker killed mid-run; a
dead scheduler address is a one-line error (exit 5) that writes nothing; a scheduler lost mid-run keeps the
committed pairs and the next run resumes. The local path never imports distributed.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from colmap_helpers import FAST, ROOT, cli, copy_db, file_bytes, table_rows

distributed = pytest.importorskip("distributed", reason="needs distributed: pip install 'certinit[dask]'")

from certinit.runner.cluster import ClusterError, TaskSizer, connect  # noqa: E402
from certinit.colmap.writer import CERT_TABLE  # noqa: E402
from certinit.runner.pair import CertifySettings  # noqa: E402
from certinit.runner.project import certify_project  # noqa: E402

SAMPLE = ROOT / "sample_data" / "database.db"
SETTINGS = CertifySettings(**FAST)
#: the pairs certified (of the sample's 15): enough for a kill mid-run, few enough for a fast test
PAIRS = [(1, 2), (1, 3), (1, 4), (1, 5), (1, 6), (2, 3), (2, 4), (2, 5), (2, 6), (3, 4)]
N = len(PAIRS)
#: columns that differ between two runs of the same certificate
TIMINGS = ("seconds", "created_at")


def typed_rows(db: Path, table: str = CERT_TABLE, keys=("pair_id",)):
    """Every row of ``table`` as {column: (SQLite type, value)}, timings left out, by its key columns."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        cols = [r[1] for r in con.execute(f"PRAGMA table_info({table})") if r[1] not in TIMINGS]
        sel = ", ".join(f'typeof("{c}"), "{c}"' for c in cols)
        rows = con.execute(f"SELECT {sel} FROM {table}").fetchall()
    finally:
        con.close()
    out = {}
    for row in rows:
        d = {c: (row[2 * i], row[2 * i + 1]) for i, c in enumerate(cols)}
        out[tuple(d[k][1] for k in keys)] = d
    return out


def cert_rows(db: Path):
    return typed_rows(db)


def assert_same_certificates(db: Path, reference: Path) -> None:
    a, b = cert_rows(db), cert_rows(reference)
    assert sorted(a) == sorted(b) and len(a) == N
    for pid in b:
        for col in b[pid]:
            assert a[pid][col] == b[pid][col], (pid, col)
    assert table_rows(db) == table_rows(reference)  # the geometries written back, byte for byte


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    db = copy_db(SAMPLE, tmp_path_factory.mktemp("local") / "database.db")
    res = certify_project(str(db), settings=SETTINGS, pairs=PAIRS, workers=2)
    assert len(res.results) == N
    return db


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as c:
        yield c


@pytest.fixture
def client(cluster):
    with distributed.Client(cluster, set_as_default=False) as c:
        c.wait_for_workers(2, timeout=60)
        yield c


def test_certificates_identical_to_the_local_run(local_run, client, tmp_path):
    db = copy_db(SAMPLE, tmp_path / "database.db")
    seen = []
    res = certify_project(str(db), settings=SETTINGS, pairs=PAIRS, client=client,
                          progress=lambda p: seen.append(p.done))
    assert seen == list(range(1, N + 1))  # the progress callback as for local runs
    assert all(r.threads == 1 for r in res.results)  # one engine thread per pair on workers
    assert_same_certificates(db, local_run)
    # resume works unchanged: a second run finds every pair done
    again = certify_project(str(db), settings=SETTINGS, pairs=PAIRS, client=client)
    assert not again.results and len(again.already_done) == N


def test_a_killed_worker_loses_nothing(local_run, client, tmp_path):
    db = copy_db(SAMPLE, tmp_path / "database.db")
    pids = client.run(os.getpid)
    assert len(pids) == 2
    killed = []

    busy = []

    def progress(p):
        if not killed:  # both workers are busy: one task each running, one queued each (1 pair per task)
            address, victim = sorted(pids.items())[0]
            busy.extend(client.processing()[address])  # the tasks it holds now, lost with it
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    res = certify_project(str(db), settings=SETTINGS, pairs=PAIRS, client=client, progress=progress, task_seconds=1e-3,
                          batch_size=1)
    assert killed and busy and len(res.results) == N
    assert all(r.status != "FAILED" for r in res.results)
    assert_same_certificates(db, local_run)
    client.wait_for_workers(2, timeout=60)  # the nanny restarted the killed worker
    assert killed[0] not in client.run(os.getpid).values()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_dead_scheduler_is_a_one_line_error_nothing_written(tmp_path):
    db = copy_db(SAMPLE, tmp_path / "database.db")
    before = file_bytes(db)
    address = f"tcp://127.0.0.1:{free_port()}"
    r = cli("certify", db, "--scheduler", address, "--scheduler-timeout", "1", "--no-progress", timeout=120)
    assert r.returncode == 5, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines[-1] == f"certinit: error: {address}: cannot reach the Dask scheduler (no answer within 1 s)"
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert file_bytes(db) == before and sorted(os.listdir(tmp_path)) == ["database.db"]
    r = cli("certify", db, "--scheduler", address, "--scheduler-file", tmp_path / "s.json")
    assert r.returncode == 2 and "mutually exclusive" in r.stderr
    r = cli("certify", db, "--scheduler-file", tmp_path / "missing.json", "--scheduler-timeout", "0.2")
    # a scheduler file that never appears: the scheduler was not reached (exit 5, docs/cli.md), not bad input
    assert r.returncode == 5 and r.stderr.strip().endswith("missing.json: no such scheduler file (waited 0.2 s)")
    assert file_bytes(db) == before
    assert "5    the Dask scheduler cannot be reached or was lost" in cli("certify", "--help").stdout


def test_lost_scheduler_keeps_committed_pairs_and_resumes(local_run, tmp_path):
    sfile = tmp_path / "scheduler.json"
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                              "--port", "0", "--no-dashboard", "--scheduler-file", str(sfile)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    worker = None
    try:
        client = connect(scheduler_file=str(sfile), timeout_s=60)
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
                                   str(sfile), "--nthreads", "1", "--no-dashboard", "--no-nanny"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        client.wait_for_workers(1, timeout=60)
        db = copy_db(SAMPLE, tmp_path / "database.db")
        done = []

        def progress(p):
            done.append(p.done)
            if p.done == 2:
                sched.kill()

        with pytest.raises(ClusterError) as e:
            certify_project(str(db), settings=SETTINGS, pairs=PAIRS, client=client, progress=progress,
                            task_seconds=1e-3)
        msg = str(e.value)
        assert "lost the Dask scheduler" in msg and "run the same command to continue" in msg
        assert "\n" not in msg and e.value.exit_code == 5
        from certinit.runner.cluster import close_quietly
        close_quietly(client)
        assert len(cert_rows(db)) == len(done) >= 2  # every finished pair committed
        res = certify_project(str(db), settings=SETTINGS, pairs=PAIRS)  # the next (local) run resumes
        assert len(res.already_done) == len(done) and len(res.results) == N - len(done)
        assert_same_certificates(db, local_run)
    finally:
        for p in (worker, sched):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=30)


def test_task_sizer():
    s = TaskSizer(2.0, total_cost=1000.0)
    assert s.target_cost(4) == 0.0  # one job per task until the first task is back
    s.observe(100.0, 0.5)  # 5 ms per unit
    assert s.target_cost(1) == pytest.approx(400.0)  # 2 s of work
    s.submitted(900.0)  # 100 units left: 0.5 s of work for 2 threads, 2 tasks each
    assert s.target_cost(2) == pytest.approx(25.0)


def test_the_local_path_never_imports_distributed(tmp_path):
    db = copy_db(SAMPLE, tmp_path / "database.db")
    code = (
        "import sys\n"
        "from certinit.runner.pair import CertifySettings\nfrom certinit.runner.project import certify_project\n"
        f"r = certify_project({str(db)!r}, settings=CertifySettings(gap_tol=0.05), pairs=[(1, 2)], dry_run=True)\n"
        "assert len(r.results) == 1\n"
        "from certinit_cli.main import main\n"
        f"try:\n    main([\"certify\", {str(db)!r}, \"--gap-tol\", \"0.05\", \"--pair\", \"1\", \"2\", \"-q\"])\n"
        "except SystemExit as e:\n    assert e.code in (0, 1), e.code\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('distributed', 'dask'))))\n")
    r = subprocess.run([sys.executable, "-c", "import json\n" + code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == []


def test_audit_identical_to_the_local_run(client, tmp_path):
    from certinit.audit import audit_reconstruction
    from certinit.colmap.audit_table import AUDIT_TABLE

    model = ROOT / "sample_data" / "gt"
    spec = dict(pairs="1 5,2 5,3 5,5 6", images="3,4")  # the fast items of the sample (~0.3 s each)
    local = copy_db(SAMPLE, tmp_path / "local" / "database.db")
    remote = copy_db(SAMPLE, tmp_path / "remote" / "database.db")
    a = audit_reconstruction(str(local), str(model), **spec)
    b = audit_reconstruction(str(remote), str(model), **spec, client=client, task_seconds=1e-3, keep_data=True)
    assert len(a.items) == len(b.items) == 6 and all(it.status == "OPTIMAL" for it in b.items)
    assert all(it.certificate is not None for it in b.items)  # the certificates travel back (plots)
    ra, rb = (typed_rows(db, AUDIT_TABLE, keys=("kind", "item_id")) for db in (local, remote))
    assert ra == rb and len(ra) == 6
    r = cli("audit", remote, "--model", model, "--pairs", "none", "--images", "3",
            "--scheduler", f"tcp://127.0.0.1:{free_port()}", "--scheduler-timeout", "0.5", "--no-progress")
    assert r.returncode == 5 and r.stderr.count("\n") == 1 and "cannot reach the Dask scheduler" in r.stderr


def test_ctrl_c_saves_the_finished_pairs(local_run, client, tmp_path):
    db = copy_db(SAMPLE, tmp_path / "database.db")

    def progress(p):
        if p.done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        certify_project(str(db), settings=SETTINGS, pairs=PAIRS, client=client, progress=progress,
                        task_seconds=1e-3)
    assert len(cert_rows(db)) == 2
    res = certify_project(str(db), settings=SETTINGS, pairs=PAIRS, client=client)  # resume
    assert len(res.already_done) == 2 and len(res.results) == N - 2
    assert_same_certificates(db, local_run)


def _exit_worker() -> int:
    os._exit(1)


def test_a_job_that_kills_its_workers_is_handed_to_on_killed():
    """allowed-failures 0: the first death is a KilledWorker. A task of 4 jobs is split into one-job tasks;
    the job that still kills its worker goes to on_killed, the others' results come back."""
    import functools

    import dask

    from certinit.runner.cluster import run_jobs_on_client

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                     dashboard_address=None) as cl, \
            distributed.Client(cl, set_as_default=False) as c:
        c.wait_for_workers(1, timeout=60)
        c.submit(int, 0).result()  # one task back: the next task packs every job (target 1e9 s of cost)
        jobs = [(i, _exit_worker if i == 2 else functools.partial(int, 10 * i)) for i in range(4)]
        got, flushed = {}, []
        run_jobs_on_client(c, jobs, handle=got.__setitem__, flush=lambda: flushed.append(1),
                           on_interrupt=lambda: None, on_killed=lambda k, why: f"killed: {why}",
                           task_seconds=1e9)
    assert sorted(got) == [0, 1, 2, 3] and (got[0], got[1], got[3]) == (0, 10, 30)
    assert got[2].startswith("killed: the Dask worker running it died every time") and flushed
