"""Try registration methods in turn; the first that succeeds wins.

Each chain entry is a plugin name or a config mapping (``{name: markers, dictionary:
DICT_4X4_50}``), built through the registry up front, so a bad entry fails at once.
The result's ``details["tried"]`` lists every attempt and why the failed ones failed;
when all fail, the error lists each method's reason.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from nfp import registry
from nfp.errors import ConfigError
from nfp.registration import Registrar, Registration, RegistrationError
from nfp.registry import register


@register("registration", "auto")
class AutoRegistration:
    """Args:
        chain: plugin names or config mappings, tried in order.
    """

    def __init__(self, chain: Sequence[str | Mapping[str, Any]] = ("sift", "markers",
                                                                  "corner_box")) -> None:
        cfgs = [{"name": c} if isinstance(c, str) else dict(c) for c in chain]
        if not cfgs or any(c.get("name") == "auto" for c in cfgs):
            raise ConfigError("registration=auto: chain must name at least one method, and "
                              f"not auto itself; got {list(chain)}")
        self.chain: list[tuple[str, Registrar]] = [
            (str(c["name"]), registry.build("registration", c)) for c in cfgs]

    def __call__(self, near: np.ndarray, far: np.ndarray) -> Registration:
        tried: list[dict[str, Any]] = []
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
