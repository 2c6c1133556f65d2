"""``python -m nfp``: a thin Hydra wrapper over :func:`nfp.app.run`."""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from nfp import app, plugins
from nfp._resources import CONF_DIR
from nfp.config import register_configs
from nfp.errors import NfpError

register_configs()


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def _hydra_main(cfg: DictConfig) -> None:
    app.run_cli(cfg, HydraConfig.get().runtime.output_dir)


def main() -> None:
    argv = sys.argv[1:]
    try:
        config_dirs = plugins.discover(plugins.override_plugin_dirs(argv))
    except NfpError as exc:
        print(f"nfp: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    override = plugins.search_path_override(config_dirs)
    if override:
        sys.argv.insert(1, override)
    _hydra_main()


if __name__ == "__main__":
    main()
