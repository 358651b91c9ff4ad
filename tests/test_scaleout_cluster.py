"""Segmented encoding on a Dask LocalCluster (two worker processes, loopback only): the same
bytes as without workers, a worker killed in a task, a run interrupted and resumed, bad input,
and rd_sweep's table."""
from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

distributed = pytest.importorskip("distributed", reason="the 'distributed' extra is not installed")

from pccodec.scaleout.run import encode_segmented  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FIXED = dict(gop_threshold=1, max_gop=2, threads=1)


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  silence_logs=logging.ERROR) as c, distributed.Client(c) as cl:
        yield c, cl


@pytest.fixture(scope="module")
def serial(small_walk, tmp_path_factory):
    """The stream of segments of 2 coded here, one after another."""
    out = tmp_path_factory.mktemp("serial") / "serial.spc"
    encode_segmented(small_walk.ply_paths, out, segment=2, skeleton=small_walk.skeleton_path,
                     **FIXED)
    return out.read_bytes()


def test_cluster_output_is_the_serial_bytes(tmp_path, small_walk, serial, cluster):
    out = tmp_path / "c.spc"
    seen = []
    s = encode_segmented(small_walk.ply_paths, out, segment=2, skeleton=small_walk.skeleton_path,
                         scheduler=cluster[0].scheduler_address,
                         progress=lambda st, d, n: seen.append((st, d, n)), **FIXED)
    assert out.read_bytes() == serial
    assert s.segments == 2 and len(s.segment_seconds) == 2
    # one bar over the run's frames: it ends at all of them, never goes back
    enc = [d for st, d, n in seen if st == "encode"]
    assert enc[-1] == 4 and enc == sorted(enc)


def test_killed_worker_task_runs_again_with_the_same_output(tmp_path, small_walk, serial,
                                                            cluster):
    c, client = cluster
    pids = client.run(os.getpid)                  # worker address -> its process
    killed = []

    def progress(stage, done, total):
        # A first frame of the two 2-frame segments is coded: the workers still busy are in
        # the middle of their task.
        if stage == "encode" and 0 < done < total and not killed:
            busy = [w for w, tasks in client.processing().items() if tasks and w in pids]
            if busy:
                os.kill(pids[busy[0]], signal.SIGKILL)
                killed.append(pids[busy[0]])

    out = tmp_path / "k.spc"
    s = encode_segmented(small_walk.ply_paths, out, segment=2, skeleton=small_walk.skeleton_path,
                         scheduler=c.scheduler_address, progress=progress, **FIXED)
    assert killed, "no worker was busy when the first frame was reported"
    assert s.restarted >= 1                       # the killed worker's task was started again
    assert out.read_bytes() == serial
    client.wait_for_workers(2, timeout=60)        # the nanny replaced it


def test_bad_frame_on_a_worker_is_one_typed_line(tmp_path, small_walk, cluster):
    src = tmp_path / "in"
    src.mkdir()
    for p in small_walk.ply_paths:
        shutil.copy(p, src)
    bad = sorted(src.glob("*.ply"))[3]
    bad.write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n")
    r = subprocess.run([sys.executable, "-m", "pccodec.cli.spc_encode", str(src), "-o",
                        str(tmp_path / "o.spc"), "--scheduler", cluster[0].scheduler_address,
                        "--segment", "2", "--intra-only"], capture_output=True, text=True,
                       cwd=ROOT)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and bad.name in lines[0], r.stderr
    assert list(tmp_path.glob("o.spc*")) == []


def test_interrupted_run_leaves_no_output_and_resumes(tmp_path, small_walk):
    # Twelve one-frame segments, so that the run is still going when the first one is stored
    # and Ctrl-C arrives (with four, a fast machine could finish before the signal).
    frames = tmp_path / "frames"
    frames.mkdir()
    plys = [frames / f"frame_{i:04d}.ply" for i in range(12)]
    for i, ply in enumerate(plys):
        ply.symlink_to(small_walk.ply_paths[i % len(small_walk.ply_paths)])
    store, out = tmp_path / "store", tmp_path / "o.spc"
    cmd = [sys.executable, "-m", "pccodec.cli.spc_encode", str(frames),
           "-o", str(out), "--workers", "2", "--segment", "1", "--intra-only", "--resume",
           str(store), "--json"]
    # Ctrl-C as on a terminal: a shell that starts a job in the background (as CI runners may)
    # passes it SIGINT ignored, and Python then installs no KeyboardInterrupt handler.
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         cwd=ROOT, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 300
        while not list(store.glob("seg-*.json")) and p.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)              # Ctrl-C once a segment is stored
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert list(tmp_path.glob("o.spc*")) == []    # no partial stream, no temporary left
    kept = len(list(store.glob("seg-*.json")))
    assert 1 <= kept < len(plys)
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, check=True)
    info = json.loads(r.stdout)
    assert info["segments_reused"] == kept
    assert len(info["segment_seconds"]) == len(plys) - kept   # only the others were coded
    ref = tmp_path / "ref.spc"
    encode_segmented(plys, ref, segment=1, intra_only=True)
    assert out.read_bytes() == ref.read_bytes()


def test_rd_sweep_on_the_cluster_gives_the_serial_table(tmp_path, small_walk, cluster):
    sys.path.insert(0, str(ROOT / "tools"))
    import rd_sweep
    args = [str(p) for p in small_walk.ply_paths[:2]] + [
        "--points", "voxel_size=2,intra_only=true;voxel_size=4,motion=none", "--no-draco",
        "--no-d2", "--quiet"]
    assert rd_sweep.main(args + ["-o", str(tmp_path / "serial")]) == 0
    assert rd_sweep.main(args + ["-o", str(tmp_path / "cluster"), "--scheduler",
                                 cluster[0].scheduler_address]) == 0
    timing = {"enc_fps", "dec_fps"}

    def table(d):
        rows = json.loads((tmp_path / d / "rd_table.json").read_text())["rows"]
        return [{k: v for k, v in r.items() if k not in timing} for r in rows]

    assert len(table("serial")) == 2
    assert table("cluster") == table("serial")
    assert (tmp_path / "cluster" / "rd_frames.csv").read_text() == \
        (tmp_path / "serial" / "rd_frames.csv").read_text()
