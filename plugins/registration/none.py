"""No registration: the pair is already aligned (a tripod, a pre-rectified data set).

Pixel (i, j) of the far photo is taken to see the same point as pixel (i, j) of the near
one, so both must have the same size. The pair's measured agreement
(:func:`nfp.capture.registration.identity_agreement`) is recorded, not enforced: ``none`` is the
user's statement that the pair is aligned (``registration=auto`` checks it instead).
"""

from __future__ import annotations

import numpy as np

from nfp.capture.registration import Registration, identity_agreement, identity_registration
from nfp.registry import register


@register("registration", "none")
class NoRegistration:
    """The identity homography; photos of different sizes are an error."""

    def __call__(self, near: np.ndarray, far: np.ndarray) -> Registration:
        reg = identity_registration(near, far, "none")
        reg.details["agreement"] = identity_agreement(near, far).to_json()
        return reg
