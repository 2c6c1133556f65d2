"""An independent numpy renderer of CONVENTIONS section 3, written from the formulas
(not from nfp.physics.render), for cross-checking the torch renderer and the relation maps."""

from __future__ import annotations

import numpy as np


def render_flat(d, r, s, n_pix: int, h: float, energy: float = 16.0) -> np.ndarray:
    """Co-located capture of a flat, uniform material from (0, 0, h), float64 ``(3, N, N)``."""
    d = np.asarray(d, np.float64).reshape(3, 1, 1)
    s = np.asarray(s, np.float64).reshape(3, 1, 1)
    j = np.arange(n_pix)
    x = -1 + 2 * j / (n_pix - 1)
    xx, yy = np.meshgrid(x, -x)  # row 0 is y = +1
    to_l = np.stack([-xx, -yy, np.full_like(xx, h)])
    dist2 = (to_l**2).sum(0)
    lv = to_l / np.sqrt(dist2)  # l = v (co-located), h = l
    cos = np.maximum(lv[2], 1e-12)  # n = (0, 0, 1): n.l = n.v = n.h, v.h = 1
    alpha = max(r, 0.05) ** 2
    dd = alpha**2 / (np.pi * (cos**2 * (alpha**2 - 1) + 1) ** 2)
    k = alpha / 2
    g1 = cos / (cos * (1 - k) + k)
    f = s + (1 - s) * 2.0 ** ((-5.55473 * 1.0 - 6.98316) * 1.0)
    brdf = d / np.pi + dd * g1 * g1 * f / (4 * cos * cos)
    return energy * brdf * cos / dist2
