"""LoFTR dense matching (kornia) and a MAGSAC++ homography, for weakly textured samples.

Weights are never downloaded: they are read from ``weights: PATH`` or from the torch hub
cache, under the file name kornia's own download would use
(``<torch.hub.get_dir()>/checkpoints/loftr_outdoor.ckpt`` for ``pretrained: outdoor``),
a ``{"state_dict": ...}`` checkpoint. The model is loaded at the first pair, so a
missing file fails that pair with a message naming the file (``auto`` then moves on).
"""

from __future__ import annotations

import copy
from functools import partial
from pathlib import Path

import numpy as np
import torch
from kornia.feature import LoFTR
from kornia.feature.loftr import loftr as kornia_loftr

from nfp.capture.registration import (
    MAX_CORNER_SPREAD,
    PERSPECTIVE_STD,
    Registration,
    RegistrationError,
    check_perspective_std,
    downscale,
    fit_matches,
    refine_ecc,
    to_gray8,
)
from nfp.errors import ConfigError, InputError
from nfp.registry import register


def checkpoint_name(pretrained: str) -> str:
    """The file name kornia caches the ``pretrained`` LoFTR weights under."""
    url = kornia_loftr.urls[pretrained]
    return str(url[0] if isinstance(url, list) else url).rsplit("/", 1)[-1]


def hub_checkpoint(pretrained: str) -> Path:
    """Where kornia's download would put the weights: the torch hub cache."""
    return Path(torch.hub.get_dir()) / "checkpoints" / checkpoint_name(pretrained)


def load_loftr(path: Path, pretrained: str) -> LoFTR:
    """A LoFTR in evaluation mode with the weights of ``path`` (raw or ``{"state_dict"}``)."""
    cfg = copy.deepcopy(kornia_loftr.default_cfg)
    # kornia switches this on for the 'indoor_new' weights, which were trained with it.
    cfg["coarse"]["temp_bug_fix"] = pretrained == "indoor_new"
    model = LoFTR(pretrained=None, config=cfg)
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        state = ckpt.get("state_dict", ckpt) if isinstance(ckpt, dict) else ckpt
        model.load_state_dict(state)
    except (RuntimeError, OSError, AttributeError, TypeError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise InputError(path, f"not a LoFTR checkpoint ({first})") from None
    return model.eval()


@register("registration", "loftr")
class LoftrRegistration:
    """Args:
        weights: checkpoint file; ``None``: the torch hub cache (see the module docstring).
        pretrained: which kornia weights (``outdoor``, ``indoor``, ``indoor_new``): sets
            the cached file name and the model variant.
        max_side: long side (px) of the images LoFTR sees (its cost grows with the area).
        confidence: matches below this coarse matching score are dropped.
        min_inliers: fewer inliers than this is a failure.
        threshold_px: MAGSAC++ inlier threshold, in near pixels at matching size.
        refine_side: near long side (px) of the final ECC polish; ``None``: no polish.
        max_corner_spread: how far (share of the near photo's long side) the corners may
            move between fits to subsets of the inliers; ``None``: not checked.
        perspective_std: the prior's standard deviation of the homography's perspective
            terms (a hand-held phone's tilt:
            :func:`nfp.capture.registration.perspective_prior`); ``None``: none.
        device: torch device; ``None``: CUDA when available, else CPU.
    """

    def __init__(self, weights: str | None = None, pretrained: str = "outdoor",
                 max_side: int = 640, confidence: float = 0.5, min_inliers: int = 12,
                 threshold_px: float = 2.0, refine_side: int | None = 512,
                 max_corner_spread: float | None = MAX_CORNER_SPREAD,
                 perspective_std: float | None = PERSPECTIVE_STD,
                 device: str | None = None) -> None:
        if pretrained not in kornia_loftr.urls:
            raise ConfigError(f"registration=loftr: pretrained must be one of "
                              f"{', '.join(kornia_loftr.urls)}, got {pretrained}")
        self.weights = None if weights is None else Path(weights).expanduser()
        self.pretrained, self.max_side, self.confidence = pretrained, max_side, confidence
        self.min_inliers, self.threshold_px = min_inliers, threshold_px
        self.refine_side, self.max_corner_spread = refine_side, max_corner_spread
        self.perspective_std = check_perspective_std("loftr", perspective_std)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self._model: LoFTR | None = None

    def model(self) -> LoFTR:
        """The loaded model (on the first call)."""
        if self._model is None:
            path = self.weights or hub_checkpoint(self.pretrained)
            if not path.is_file():
                url = kornia_loftr.urls[self.pretrained]
                raise RegistrationError("loftr", f"weights not found: put {path.name} "
                                        f"(from {url[0] if isinstance(url, list) else url}) at "
                                        f"{path}, or set registration.weights=PATH")
            self._model = load_loftr(path, self.pretrained).to(self.device)
        return self._model

    def __call__(self, near: np.ndarray, far: np.ndarray) -> Registration:
        model = self.model()
        grays = to_gray8(near), to_gray8(far)
        (gn, sn), (gf, sf) = (downscale(g, self.max_side) for g in grays)

        def tensor(g: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(g).to(self.device, torch.float32)[None, None] / 255

        with torch.inference_mode():
            out = model({"image0": tensor(gf), "image1": tensor(gn)})
        keep = (out["confidence"] >= self.confidence).cpu().numpy()
        # LoFTR puts pixel centres at +0.5 (its reference frame); ours are integers.
        far_pts = out["keypoints0"].cpu().numpy().astype(np.float64)[keep] - 0.5
        near_pts = out["keypoints1"].cpu().numpy().astype(np.float64)[keep] - 0.5
        refine = None if self.refine_side is None else partial(refine_ecc, *grays,
                                                               side=self.refine_side)
        return fit_matches("loftr", far_pts, near_pts, far_scale=sf, near_scale=sn,
                           near_shape=near.shape, far_shape=far.shape,
                           threshold_px=self.threshold_px, min_inliers=self.min_inliers,
                           max_spread=self.max_corner_spread,
                           perspective_std=self.perspective_std, refine=refine,
                           details={"matches": int(keep.sum())})
