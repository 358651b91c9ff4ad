"""The decoding path loads no encoder module and none of scipy, open3d, trimesh, Dask: a player can
embed pccodec with numpy + numba only. Checked in a fresh interpreter that really decodes, with
those packages made unimportable (numba itself tries `import scipy` when it is installed, so
merely looking at sys.modules would blame numba; blocking them proves the decoder needs none)."""
import json
import subprocess
import sys

import pccodec

FORBIDDEN_PREFIXES = ("scipy", "open3d", "trimesh", "DracoPy", "plyfile", "matplotlib", "sklearn",
                      "pccodec.skeleton", "pccodec.synth", "pccodec.metrics", "pccodec.api",
                      "pccodec.voxelize", "pccodec.sequence_encoder",
                      "pccodec.motion.motion_estimation", "pccodec.motion.block_search",
                      "pccodec.cli.spc_encode", "pccodec.scaleout", "dask", "distributed")

SCRIPT = """
import importlib.abc, json, sys
BLOCKED = ("scipy", "open3d", "trimesh", "DracoPy", "plyfile", "matplotlib", "sklearn", "dask",
           "distributed")

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is blocked for this test")
        return None

sys.meta_path.insert(0, Block())
import pccodec.sequence_decoder as d
import pccodec.stream_decoder as s
import pccodec.playback  # the player's clock and its file/URL source embed too
with d.SpcReader(sys.argv[1]) as r:
    n = [len(f) for f in r]
    mid = len(r[len(r) - 1])
data = open(sys.argv[1], "rb").read()
dec = s.StreamDecoder()
streamed = []
for i in range(0, len(data), 999):
    dec.feed(data[i:i + 999])
    streamed += [len(f) for f in dec.frames_ready()]
dec.close()
print(json.dumps({"points": n, "last": mid, "streamed": streamed,
                  "modules": sorted(sys.modules)}))
"""


def test_decoder_imports_nothing_from_the_encoder(tmp_path, small_walk):
    path = tmp_path / "s.spc"
    pccodec.encode(small_walk.ply_paths, path, skeleton=small_walk.skeleton_path,
                   gop_threshold=1, block_motion=True)
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(path)], capture_output=True,
                         text=True, check=True)
    info = json.loads(out.stdout)
    assert len(info["points"]) == 4 and all(p > 0 for p in info["points"])
    assert info["streamed"] == info["points"]          # the push decoder ran too
    bad = [m for m in info["modules"] if m.startswith(FORBIDDEN_PREFIXES)
           or (m.startswith("pccodec.") and m.endswith("_encoder"))]
    assert bad == []
    # the predicted-frame path really ran: skinning and colour decoding were loaded
    assert {"pccodec.geometry.octree_decoder", "pccodec.attributes.colour_decoder",
            "pccodec.motion.predict", "pccodec.motion.block_motion",
            "pccodec.stream_decoder", "pccodec.playback",
            "pccodec.byte_source"} <= set(info["modules"])
