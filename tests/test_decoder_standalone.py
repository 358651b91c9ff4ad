"""The decoding path loads no encoder module and none of scipy, open3d, trimesh: a player can
embed pccodec with numpy + numba only. Checked in a fresh interpreter that really decodes."""
import json
import subprocess
import sys

import numpy as np

import pccodec

FORBIDDEN_PREFIXES = ("scipy", "open3d", "trimesh", "DracoPy", "plyfile", "matplotlib", "sklearn",
                      "pccodec.skeleton", "pccodec.synth", "pccodec.metrics", "pccodec.api",
                      "pccodec.voxelize", "pccodec.sequence_encoder",
                      "pccodec.motion.motion_estimation", "pccodec.cli.spc_encode")

SCRIPT = """
import json, sys
import pccodec.sequence_decoder as d
with d.SpcReader(sys.argv[1]) as r:
    n = [len(f) for f in r]
    mid = len(r[len(r) - 1])
print(json.dumps({"points": n, "last": mid, "modules": sorted(sys.modules)}))
"""


def _body(t, n=3000, seed=0):
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(0, 2 * np.pi, n), rng.uniform(0, np.pi, n)
    pos = np.stack([60 + 40 * np.cos(u) * np.sin(v) + t, 64 + 50 * np.cos(v),
                    60 + 30 * np.sin(u) * np.sin(v)], axis=1)
    return np.round(pos), rng.integers(0, 256, size=(n, 3), dtype=np.uint8)


def test_decoder_imports_nothing_from_the_encoder(tmp_path):
    frames = [_body(t) for t in range(3)]
    path = tmp_path / "s.spc"
    pccodec.encode(frames, path, motion="none")
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(path)], capture_output=True,
                         text=True, check=True)
    info = json.loads(out.stdout)
    assert len(info["points"]) == 3 and all(p > 0 for p in info["points"])
    bad = [m for m in info["modules"] if m.startswith(FORBIDDEN_PREFIXES)
           or (m.startswith("pccodec.") and m.endswith("_encoder"))]
    assert bad == []
    assert "pccodec.geometry.octree_decoder" in info["modules"]
