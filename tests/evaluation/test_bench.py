"""``task=bench`` at tiny sizes: the report's structure, not the machine's speed."""

from __future__ import annotations

import json
import math
import platform

import pytest

from nfp.app import runner as app
from nfp.app.loading import compose_config
from nfp.errors import ConfigError

TINY = [
    "task=bench", "task.repeats=1", "task.warmup=0", "infer.tile=32", "infer.overlap=8",
    "task.inference.sizes=[32]", "task.inference.paper_sizes=[32]",
    "task.inference.repeats=1", "task.inference.warmup=0",
    "task.tiled.sizes=[32,64]", "task.tiled.repeats=1", "task.tiled.warmup=0",
    "task.renderer.sizes=[16]", "task.training.batch=2", "task.training.resolution=32",
    "task.training.sample_size=32", "task.training.bank=2", "data.bank_workers=0",
    "task.optim.resolution=16", "task.optim.iterations=2",
    "task.refine.resolution=16",
    "task.registration.plugins=[sift,no_such_plugin]", "task.registration.sizes=[[160,120]]",
    "task.matmul.size=64", "task.matmul.resolution=32",
    "task.targets.latency_size=32", "task.targets.tiled_size=64",
]
TIMED = {"inference": "median_s", "tiled": "s_per_mpx", "renderer": "mpx_per_s",
         "training": "crops_per_s", "optim": "median_s", "refine": "median_s",
         "registration": "median_s",
         "matmul": "fraction"}


def positive(x: object) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def test_bench_writes_every_section_with_positive_figures(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("NFP_CACHE", str(tmp_path / "cache"))  # the training section's bank
    record = app.run(compose_config(TINY), tmp_path / "run")
    tmp_path = tmp_path / "run"
    saved = json.loads((tmp_path / "bench.json").read_text())
    assert saved["sections"].keys() == TIMED.keys() == record["sections"].keys()
    assert {"cpu", "cores", "torch_threads", "torch", "device", "python"} <= saved["machine"].keys()
    for name, key in TIMED.items():
        timed = [r for r in saved["sections"][name]["rows"] if key in r]
        assert timed and all(positive(r[key]) for r in timed), name
    inference = {(r["model"], r["size"]): r for r in saved["sections"]["inference"]["rows"]}
    for row in inference.values():
        assert row["status"] == "ok"
        assert positive(row["setup_rss_mib"]) and row["peak_rss_mib"] >= row["setup_rss_mib"]
    assert positive(saved["sections"]["optim"]["ratio"])
    assert {r["data"] for r in saved["sections"]["training"]["rows"]} == {"generated", "bank"}
    assert all(positive(v) for v in saved["sections"]["training"]["bank_speedup"].values())
    assert saved["sections"]["training"]["keep_freed_memory"] is (platform.libc_ver()[0] == "glibc")
    assert positive(saved["sections"]["matmul"]["matmul_gflops"])
    plugins = {r["plugin"]: r["status"] for r in saved["sections"]["registration"]["rows"]}
    assert plugins["no_such_plugin"].startswith("skipped")
    assert saved["sections"]["tiled"]["rows"][0]["deviation_pct"] == 0
    # Every target is measured at these sizes, and evaluated rather than asserted.
    assert len(saved["targets"]) == 5
    assert all(positive(t["measured"]) and isinstance(t["met"], bool) for t in saved["targets"])
    md = (tmp_path / "bench.md").read_text()
    assert "## Targets" in md and "| model=small" in md
    printed = capsys.readouterr().out
    assert "[bench] inference: model=paper 32 px" in printed and "## Targets" in printed


def test_sections_can_be_switched_off(tmp_path):
    app.run(compose_config([*TINY, "task.sections=[renderer]"]), tmp_path)
    saved = json.loads((tmp_path / "bench.json").read_text())
    assert list(saved["sections"]) == ["renderer"]
    assert all(t["measured"] is None and t["met"] is None for t in saved["targets"])
    with pytest.raises(ConfigError, match="already exists"):  # a run never overwrites one
        app.run(compose_config([*TINY, "task.sections=[renderer]"]), tmp_path)


def test_unknown_section_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="known: inference, tiled"):
        app.run(compose_config([*TINY, "task.sections=[inferense]"]), tmp_path)
