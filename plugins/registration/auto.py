"""Try registration methods in turn; the first that succeeds wins.

A pair of photos of one size is first tested as it is (``identity_first``): a tripod
or a pre-rectified data set gives pairs that are already registered, where feature
matching can only add error (or fail on smooth samples). The identity is kept when
:func:`nfp.capture.registration.identity_agreement` finds the pair agrees to within
``identity_max_offset_px``; otherwise the chain runs.

The chain maps a label to a registration config; ``conf/registration/auto.yaml``
composes the methods' own configs (``conf/registration/NAME.yaml``) into it, so their
overrides reach the chain (``registration.chain.sift.ratio=0.8``). Each member is built
through the registry up front, so a bad one fails at once.
The result's ``details["tried"]`` lists every attempt and why the failed ones failed;
when all fail, the error lists each method's reason.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from nfp import registry
from nfp.capture.registration import (
    Registrar,
    Registration,
    RegistrationError,
    identity_agreement,
    identity_registration,
)
from nfp.errors import ConfigError
from nfp.registry import register


@register("registration", "auto")
class AutoRegistration:
    """Args:
        chain: label -> registration config (``{"name": "sift", ...}``), tried in order;
            the labels name the attempts in ``details["tried"]``.
        identity_first: test a same-size pair as it is before the chain.
        identity_min_correlation: the gradient correlation a kept identity needs
            (aligned rendered pairs: 0.38-0.98; rotated by 2 degrees: <= 0.18).
        identity_max_offset_px: the residual shift (px) a kept identity may have.
    """

    def __init__(self, chain: Mapping[str, Mapping[str, Any]], identity_first: bool = True,
                 identity_min_correlation: float = 0.25,
                 identity_max_offset_px: float = 1.0) -> None:
        self.identity_first = identity_first
        self.identity_min_correlation = identity_min_correlation
        self.identity_max_offset_px = identity_max_offset_px
        if not isinstance(chain, Mapping) or not all(isinstance(c, Mapping)
                                                     for c in chain.values()):
            raise ConfigError("registration=auto: chain must map labels to registration "
                              f"configs ({{sift: {{name: sift, ...}}, ...}}); got {chain}")
        if not chain or any(c.get("name") == "auto" for c in chain.values()):
            raise ConfigError("registration=auto: chain must hold at least one method, and "
                              f"not auto itself; got {', '.join(map(str, chain)) or 'none'}")
        self.chain: list[tuple[str, Registrar]] = [
            (str(label), registry.build("registration", c)) for label, c in chain.items()]

    def __call__(self, near: np.ndarray, far: np.ndarray) -> Registration:
        tried: list[dict[str, Any]] = []
        if self.identity_first and near.shape[:2] == far.shape[:2]:
            agreement = identity_agreement(near, far)
            ok = agreement.agrees(self.identity_min_correlation, self.identity_max_offset_px)
            tried.append({"method": "none", "ok": ok, **agreement.to_json(),
                          **({} if ok else {"reason": "the pair is not aligned as given"})})
            if ok:
                return identity_registration(near, far, "none", {"tried": tried})
        for name, method in self.chain:
            try:
                reg = method(near, far)
            except RegistrationError as e:
                tried.append({"method": name, "ok": False, "reason": e.reason})
                continue
            tried.append({"method": name, "ok": True})
            reg.details["tried"] = tried
            return reg
        raise RegistrationError("auto", "every method failed: " + "; ".join(
            f"{t['method']}: {t['reason']}" for t in tried))
