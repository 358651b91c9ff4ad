"""A procedural "clothing" texture for untextured bodies, a function of rest-pose position.

Evaluated at each sample's rest-pose location (metres, y up), so the pattern travels with the
skin like a painted texture. Regions (skin, shirt, trousers, shoes) come from the caller.
Spatial detail spans 4 mm to 10 cm so that colour coding has both edges and smooth areas.
"""
from __future__ import annotations

import numpy as np

def _lattice(salt: int) -> np.ndarray:
    """A fixed 256-entry permutation (doubled) per salt: Perlin-style lattice hashing."""
    perm = np.random.default_rng(1000 + salt).permutation(256)
    return np.concatenate([perm, perm]).astype(np.int64)


_PERMS = {salt: _lattice(salt) for salt in (1, 2)}


def value_noise(p: np.ndarray, cell: float, salt: int = 1) -> np.ndarray:
    """Smooth noise in [0, 1] with features about `cell` metres across (period 256 cells)."""
    perm = _PERMS.get(salt)
    if perm is None:
        perm = _PERMS[salt] = _lattice(salt)
    g = p / cell
    i = np.floor(g).astype(np.int64)
    f = g - i
    s = f * f * (3.0 - 2.0 * f)
    i &= 255
    out = np.zeros(len(p))
    for dx in (0, 1):
        wx = s[:, 0] if dx else 1.0 - s[:, 0]
        hx = perm[i[:, 0] + dx]
        for dy in (0, 1):
            wxy = wx * (s[:, 1] if dy else 1.0 - s[:, 1])
            hxy = perm[hx + ((i[:, 1] + dy) & 255)]
            for dz in (0, 1):
                w = wxy * (s[:, 2] if dz else 1.0 - s[:, 2])
                out += w * perm[hxy + ((i[:, 2] + dz) & 255)]
    return out / 255.0


def body_colours(rest: np.ndarray, region: np.ndarray) -> np.ndarray:
    """uint8 N×3 colours for rest-pose points; region 0 skin, 1 shirt, 2 trousers, 3 shoes."""
    coarse = value_noise(rest, 0.05, 1)
    fine = value_noise(rest, 0.004, 2)
    x, y = rest[:, 0], rest[:, 1]
    out = np.empty((len(rest), 3))

    skin = np.array([222.0, 170.0, 138.0])
    out[:] = skin * (0.88 + 0.14 * coarse + 0.06 * fine)[:, None]

    # Shirt: 6 cm horizontal stripes, red and cream, with a woven grain.
    m = region == 1
    stripe = (np.floor(y[m] / 0.03).astype(np.int64) & 1)[:, None]
    shirt = np.where(stripe == 1, [[178.0, 38.0, 44.0]], [[232.0, 222.0, 198.0]])
    out[m] = shirt * (0.9 + 0.1 * coarse[m] + 0.08 * fine[m])[:, None]

    # Trousers: denim blue with a diagonal twill and faded patches.
    m = region == 2
    twill = 0.5 + 0.5 * np.sin(2 * np.pi * (x[m] + y[m]) / 0.008)
    denim = np.array([52.0, 74.0, 128.0])
    out[m] = denim * (0.75 + 0.35 * coarse[m] + 0.12 * twill)[:, None]

    # Shoes: dark uppers, white soles in the lowest 2.5 cm.
    m = region == 3
    shoe = np.where((y[m] < 0.025)[:, None], [[235.0, 235.0, 228.0]], [[45.0, 42.0, 48.0]])
    out[m] = shoe * (0.9 + 0.1 * fine[m])[:, None]
    return np.clip(np.floor(out + 0.5), 0, 255).astype(np.uint8)
