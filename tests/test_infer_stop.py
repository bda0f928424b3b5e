"""`shapo infer` batches that are stopped: a killed parent takes its workers along, SIGINT / SIGTERM stop within
seconds with the run files written, a full disk stops cleanly, a failed run-file write does not stop the batch,
and every stopped or failed frame is left so that --resume redoes it."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from detect_helpers import make_synth, sphere_prior_file
from test_infer import _infer_args, _oracle, _tiny_detector, runner

import shapo_cli
import shapo_cli.infer.batch as batch
from shapo_cli.categories import CATEGORIES
from shapo_cli.cli import app
from shapo_cli.errors import ShapoError
from shapo_cli.infer.batch import EngineSpec, InferOptions, find_captures, run_batch
from shapo_cli.infer.outputs import is_complete

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

SRC = Path(shapo_cli.__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory) -> Path:
    return make_synth(tmp_path_factory.mktemp("stop") / "synth", frames=3, seed=3)


@pytest.fixture(scope="module")
def tiny_prior(tmp_path_factory) -> Path:
    names = [f"{c}_0000000" for c in CATEGORIES]
    return sphere_prior_file(tmp_path_factory.mktemp("prior") / "tiny.pt", names, steps=10)


@pytest.fixture(scope="module")
def detector_none(tmp_path_factory) -> Path:
    """Random weights that never fire: frames without objects (quick)."""
    return _tiny_detector(tmp_path_factory.mktemp("det") / "none.pt", peak_threshold=1.0)


def _alive(pid: int) -> bool:
    """Running (a zombie, dead but not yet reaped by whoever inherited it, counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _workers_of(pid: int) -> list[int]:
    """The multiprocessing workers among ``pid``'s children (not its resource tracker)."""
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids = (task / "children").read_text().split()
        except OSError:
            continue
        for k in kids:
            try:
                cmd = Path(f"/proc/{k}/cmdline").read_bytes()
            except OSError:
                continue
            if b"spawn_main" in cmd:
                out.append(int(k))
    return out


def _maps_torch(pid: int) -> bool:
    try:
        return b"libtorch" in Path(f"/proc/{pid}/maps").read_bytes()
    except OSError:
        return False


def _wait_for(cond, timeout: float, step: float = 0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = cond()
        if value:
            return value
        time.sleep(step)
    return cond()


def _many_frames(root: Path, n: int, dest: Path) -> Path:
    """``n`` NOCS-layout frames made of links to ``root``'s first frame."""
    src = root / find_captures(root)[0].frame_id
    dest.mkdir(parents=True)
    for i in range(n):
        for p in src.parent.glob(f"{src.name}_*"):
            (dest / f"{i:04d}{p.name[len(src.name) :]}").symlink_to(p)
    return dest


def _start(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    code = "from shapo_cli.cli import main; main()"
    return subprocess.Popen(
        [sys.executable, "-c", code, *args], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )


def _pool_args(root, out, detector, prior, *extra) -> list[str]:
    return _infer_args(
        root, out, detector, prior, "--format", "json", "--workers", "2", "--threads", "1", *extra
    )


def test_workers_die_with_a_killed_parent(synth_root, tiny_prior, detector_none, tmp_path):
    root = _many_frames(synth_root, 6, tmp_path / "data")
    p = _start(_pool_args(root, tmp_path / "o", detector_none, tiny_prior))
    try:
        workers = _wait_for(lambda: len(_workers_of(p.pid)) == 2 and _workers_of(p.pid), 60)
        assert workers, "the batch never started its two workers"
        # past their start-up: building the engine (torch is imported there, after the parent-death setup)
        assert _wait_for(lambda: all(_maps_torch(w) for w in workers), 60), "the workers never loaded torch"
        p.kill()
        p.wait(10)
        assert _wait_for(lambda: not any(_alive(w) for w in workers), 5), "workers outlived their parent"
    finally:
        p.kill()
        p.communicate()


def test_parent_watch_alone_ends_an_orphan(tmp_path):
    """The portable fallback (no Linux parent-death signal): a process watching its parent's pid exits when it
    is re-parented."""
    script = (
        "import os, sys, time\n"
        "if os.fork() == 0:\n"
        "    import shapo_cli.infer.pool as pool\n"
        "    sys.platform = 'darwin'\n"
        "    pool.PARENT_POLL_S = 0.05\n"
        "    pool.die_with_parent(os.getppid())\n"
        "    print(os.getpid(), flush=True)\n"
        "    time.sleep(30)\n"
        "    os._exit(0)\n"
        "time.sleep(30)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, text=True)
    try:
        child = int(p.stdout.readline())
        assert _alive(child)
        p.kill()
        p.wait(5)
        assert _wait_for(lambda: not _alive(child), 3)
    finally:
        p.kill()
        p.communicate()


def test_sigint_stops_a_worker_batch_within_seconds(synth_root, tiny_prior, detector_none, tmp_path):
    """Ctrl-C (SIGINT to the parent alone) while the workers start: exit 130 within seconds, no traceback,
    summary.json and errors.json written, workers gone, nothing half-written."""
    root = _many_frames(synth_root, 6, tmp_path / "data")
    out = tmp_path / "o"
    p = _start(_pool_args(root, out, detector_none, tiny_prior))
    try:
        workers = _wait_for(lambda: len(_workers_of(p.pid)) == 2 and _workers_of(p.pid), 60)
        assert workers, "the batch never started its two workers"
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        text = p.communicate(timeout=30)[0].decode()
        assert p.returncode == 130, text
        assert time.monotonic() - t0 < 15, "took too long to stop"
        assert "Traceback" not in text and "interrupted by SIGINT" in text and "--resume" in text
    finally:
        p.kill()
        p.communicate()
    assert _wait_for(lambda: not any(_alive(w) for w in workers), 5)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] == "SIGINT"
    n = summary["frames_done"] + summary["frames_failed"] + summary["frames_abandoned"]
    assert n + summary["frames_not_started"] == summary["frames_total"] == 6
    assert json.loads((out / "errors.json").read_text()) == []
    for rec in summary["frames"]:
        assert is_complete(out / rec["frame"]) == (rec["status"] == "ok")
    assert not list(out.rglob(".*.tmp*"))


def _stopping_process_capture(monkeypatch, at: str, signum: int):
    """``process_capture`` that, for frame ``at``, sends ``signum`` to this process and then works on (sleeps)."""
    original = batch.process_capture

    def slow(engine, cap, out, opts, info=None):
        if cap.frame_id == at:
            (out / cap.frame_id).mkdir(parents=True, exist_ok=True)
            (out / cap.frame_id / "mask.png").write_bytes(b"half")  # a partial output
            os.kill(os.getpid(), signum)
            time.sleep(30)
        return original(engine, cap, out, opts, info)

    monkeypatch.setattr(batch, "process_capture", slow)


def test_sigterm_abandons_the_frame_in_flight_and_resume_redoes_it(
    synth_root, tiny_prior, detector_none, tmp_path, monkeypatch
):
    engine = _oracle(tiny_prior, synth_root, detector_none, iterations=1)
    caps = find_captures(synth_root)
    ids = [c.frame_id for c in caps]
    opts = InferOptions(iterations=1, formats=("json", "mask"), mesh_resolution=16)
    out = tmp_path / "o"
    before = signal.getsignal(signal.SIGTERM)
    _stopping_process_capture(monkeypatch, ids[1], signal.SIGTERM)
    t0 = time.monotonic()
    s = run_batch(caps, out, EngineSpec(), opts, engine=engine)
    assert time.monotonic() - t0 < 20 and signal.getsignal(signal.SIGTERM) is before
    assert s.interrupted == "SIGTERM" and s.not_started == 1
    assert [r["frame"] for r in s.done] == [ids[0]] and [r["frame"] for r in s.abandoned] == [ids[1]]
    assert not (out / ids[1]).exists()  # its partial output removed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] == "SIGTERM" and summary["frames_abandoned"] == 1
    monkeypatch.undo()
    s = run_batch(caps, out, EngineSpec(), opts, resume=True, engine=engine)
    assert s.interrupted is None and s.skipped == 1 and len(s.done) == 2
    assert all(is_complete(out / i) for i in ids)


def test_cli_exits_143_on_sigterm(synth_root, tiny_prior, detector_none, tmp_path, monkeypatch):
    ids = [c.frame_id for c in find_captures(synth_root)]
    _stopping_process_capture(monkeypatch, ids[0], signal.SIGTERM)
    r = runner.invoke(app, _infer_args(synth_root, tmp_path / "o", detector_none, tiny_prior, "--iters", "1"))
    assert r.exit_code == 143, r.output
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["frames_not_started"] == 2


def _enospc(path):
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))


def test_full_disk_stops_cleanly_and_resume_finishes(
    synth_root, tiny_prior, detector_none, tmp_path, monkeypatch
):
    engine = _oracle(tiny_prior, synth_root, detector_none, iterations=1)
    caps = find_captures(synth_root)
    ids = [c.frame_id for c in caps]
    opts = InferOptions(iterations=1, formats=("json", "mask", "overlay"), mesh_resolution=16)
    out = tmp_path / "o"
    original = batch.write_frame_outputs

    def full_at_second(target, result, *a, **k):
        if result.frame.frame_id == ids[1]:
            target.mkdir(parents=True, exist_ok=True)
            (target / "mask.png").write_bytes(b"half")
            (target / ".overlay.x1y2.tmp.png").write_bytes(b"half")
            raise _enospc(target / "overlay.png")
        return original(target, result, *a, **k)

    monkeypatch.setattr(batch, "write_frame_outputs", full_at_second)
    s = run_batch(caps, out, EngineSpec(), opts, engine=engine)
    assert s.stopped and "no space left on device" in s.stopped and ids[1] in s.stopped
    assert [r["frame"] for r in s.done] == [ids[0]] and [r["frame"] for r in s.failed] == [ids[1]]
    assert s.not_started == 1 and not (out / ids[2]).exists()  # the third frame never tried
    assert not (out / ids[1]).exists()  # the failed frame's partial files removed
    assert [e["frame"] for e in json.loads((out / "errors.json").read_text())] == [ids[1]]
    assert json.loads((out / "summary.json").read_text())["stopped"] == s.stopped
    monkeypatch.undo()
    s = run_batch(caps, out, EngineSpec(), opts, resume=True, engine=engine)
    assert s.stopped is None and s.skipped == 1 and len(s.done) == 2
    assert all(is_complete(out / i, opts.formats) for i in ids)
    assert json.loads((out / "errors.json").read_text()) == []


def test_cli_full_disk_is_one_line(synth_root, tiny_prior, detector_none, tmp_path, monkeypatch):
    def full(target, *a, **k):
        raise _enospc(target / "poses.json")

    monkeypatch.setattr(batch, "write_frame_outputs", full)
    r = runner.invoke(app, _infer_args(synth_root, tmp_path / "o", detector_none, tiny_prior, "--iters", "1"))
    assert r.exit_code == 1 and isinstance(r.exception, ShapoError)
    msg = str(r.exception)
    assert "no space left on device" in msg and "--resume" in msg and "\n" not in msg


def test_a_run_file_that_cannot_be_written_does_not_stop_the_batch(
    synth_root, tiny_prior, detector_none, tmp_path, monkeypatch
):
    import shutil

    root = tmp_path / "data"
    shutil.copytree(synth_root, root)
    ids = [c.frame_id for c in find_captures(root)]
    (root / f"{ids[0]}_depth.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")  # the first frame fails
    original = batch.write_text_atomic

    def no_errors_json(path, text):
        if Path(path).name == "errors.json":
            raise OSError(errno.EIO, os.strerror(errno.EIO), str(path))
        return original(path, text)

    monkeypatch.setattr(batch, "write_text_atomic", no_errors_json)
    warnings: list[str] = []
    engine = _oracle(tiny_prior, root, detector_none, iterations=1)
    opts = InferOptions(iterations=1, formats=("json",), mesh_resolution=16)
    s = run_batch(
        find_captures(root), tmp_path / "o", EngineSpec(), opts, engine=engine, on_warning=warnings.append
    )
    assert [r["frame"] for r in s.failed] == [ids[0]] and len(s.done) == 2  # the later frames were still run
    assert s.stopped is None and warnings and all("errors.json: cannot write" in w for w in warnings)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["frames_done"] == 2 and summary["write_failures"] == s.write_failures


@pytest.mark.slow
def test_sigkill_mid_frame_and_sigint_then_resume(synth_root, tiny_prior, detector_none, tmp_path):
    """Mid-batch (a frame written): SIGKILL of the parent ends its workers, no frame is written after; a SIGINT
    run then stops with summary.json, and --resume finishes every frame."""
    root = _many_frames(synth_root, 16, tmp_path / "data")
    out = tmp_path / "o"
    p = _start(_pool_args(root, out, detector_none, tiny_prior))
    try:
        assert _wait_for(lambda: list(out.glob("*/poses.json")), 300, 0.02)
        workers = _workers_of(p.pid)
        p.kill()
        p.wait(10)
        assert _wait_for(lambda: not any(_alive(w) for w in workers), 5)
    finally:
        p.kill()
        p.communicate()
    written = sorted(out.glob("*/poses.json"))
    time.sleep(2)
    assert sorted(out.glob("*/poses.json")) == written
    p = _start(_pool_args(root, out, detector_none, tiny_prior, "--resume"))
    try:
        n0 = len(written)
        assert _wait_for(lambda: len(list(out.glob("*/poses.json"))) > n0, 300, 0.02)
        p.send_signal(signal.SIGINT)
        text = p.communicate(timeout=30)[0].decode()
        assert p.returncode == 130 and "Traceback" not in text, text
    finally:
        p.kill()
        p.communicate()
    assert json.loads((out / "summary.json").read_text())["interrupted"] == "SIGINT"
    r = runner.invoke(app, _infer_args(root, out, detector_none, tiny_prior, "--format", "json", "--resume"))
    assert r.exit_code == 0, r.output
    assert all(is_complete(out / c.frame_id) for c in find_captures(root))


def _results(pool, n: int, timeout: float = 60) -> list:
    got: list = []
    end = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < end:
        got += pool.wait(0.1)
    return got


def test_pool_replaces_a_dead_worker_and_fails_only_its_task():
    """A worker that dies (here: exits in its task; in life: killed for memory) fails that task alone and is
    replaced; an exception is a task error; a worker that cannot start stops the pool (``eval`` as the task)."""
    from shapo_cli.infer.pool import WorkerPool, WorkerStartError

    with WorkerPool(1, eval) as pool:
        pool.submit("dies", ("__import__('os')._exit(3)",))
        assert _results(pool, 1) == [("dies", "died", "worker process died (exit code 3)")]
        pool.submit("ok", ("6 * 7",))
        assert _results(pool, 1) == [("ok", "ok", 42)]
        pool.submit("raises", ("1 / 0",))
        [(key, status, (message, tb))] = _results(pool, 1)
        assert (key, status, message) == ("raises", "error", "ZeroDivisionError: division by zero")
        assert "Traceback" in tb and pool.idle == 1 and pool.busy == []
    with WorkerPool(1, eval, initializer=eval, initargs=("1 / 0",)) as pool:
        pool.submit("never", ("1",))
        with pytest.raises(WorkerStartError, match="ZeroDivisionError"):
            _results(pool, 1)
