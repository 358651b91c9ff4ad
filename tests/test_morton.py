"""Morton codes and their inverse against a plain-Python bit interleave (docs/bitstream.md §8)."""
import numpy as np

from pccodec.morton import morton_codes, morton_voxels


def _interleave(x: int, y: int, z: int) -> int:
    code = 0
    for b in range(21):                       # x before y before z at each level
        code |= (((x >> b) & 1) << (3 * b + 2) | ((y >> b) & 1) << (3 * b + 1)
                 | ((z >> b) & 1) << (3 * b))
    return code


def test_codes_and_their_inverse_match_the_plain_interleave():
    rng = np.random.default_rng(7)
    vox = rng.integers(0, 1 << 21, size=(500, 3), dtype=np.int64)
    vox[:3] = [[0, 0, 0], [(1 << 21) - 1] * 3, [1, 0, 0]]
    codes = morton_codes(vox)
    assert codes.tolist() == [_interleave(*map(int, v)) for v in vox]
    np.testing.assert_array_equal(morton_voxels(codes), vox)
