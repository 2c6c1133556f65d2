"""``python -m nfp``: a thin Hydra wrapper over :func:`nfp.app.runner.run`."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from nfp import plugins
from nfp._resources import CONF_DIR
from nfp.app import runner as app
from nfp.app.config import check_overrides, register_configs
from nfp.errors import NfpError
from nfp.io import atomic_write

register_configs()


def _record_hydra(cfg: DictConfig) -> Callable[[Path], None]:
    """Writes Hydra's ``.hydra/`` (config, hydra, overrides) into a run folder.

    ``conf/config.yaml`` sets ``hydra.output_subdir: null`` so that Hydra does not write
    it before the task runs: :func:`nfp.app.runner.run` calls this only once the task's
    preflight has accepted the folder, so a refused re-run leaves the earlier run's
    record as it was.
    """
    def record(out_dir: Path) -> None:
        full = HydraConfig.instance().cfg
        files = {"config.yaml": cfg, "hydra.yaml": full,
                 "overrides.yaml": OmegaConf.create(list(HydraConfig.get().overrides.task))}
        for name, conf in files.items():
            with atomic_write(out_dir / ".hydra" / name) as tmp:
                tmp.write_text(OmegaConf.to_yaml(conf))
    return record


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def _hydra_main(cfg: DictConfig) -> None:
    app.run_cli(cfg, HydraConfig.get().runtime.output_dir, _record_hydra(cfg))


def unquoted_semicolons(argv: list[str]) -> str | None:
    """A hint for the first ``key=value`` whose value holds a ``;`` unquoted (Deschaintre
    file names do): Hydra's override grammar rejects it with a lexer error."""
    for arg in argv:
        key, sep, value = arg.partition("=")
        if sep and ";" in value and value[:1] not in "'\"":
            return (f"'{arg}': Hydra reads ';' as syntax, so quote the value inside the "
                    f"argument: \"{key}='{value}'\" (the outer quotes are for the shell)")
    return None


def main() -> None:
    argv = sys.argv[1:]
    hint = unquoted_semicolons(argv)
    if hint:
        print(f"nfp: error: {hint}", file=sys.stderr)
        raise SystemExit(2)
    try:
        check_overrides(argv)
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
