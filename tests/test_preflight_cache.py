"""The pre-flight analysis's cache (antx_offboard.runtime.preflight_cache): keyed by every input,
the stored result the computed one, best effort on a broken cache; and a second flight of the
same model and gains takes the kept result without importing python-control."""

from __future__ import annotations

import json
import math
import subprocess
from dataclasses import asdict, replace

import pytest
from e2e import ENV, fly_cmd, short_doublet

from antx_offboard.analysis import PreflightResult, preflight
from antx_offboard.files import load_config, load_model
from antx_offboard.paths import default_model_path
from antx_offboard.runtime import preflight_cache


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ANTX_OFFBOARD_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture(scope="module")
def nominal():
    return load_config(), load_model(default_model_path())


def test_the_key_changes_with_every_input(nominal):
    cfg, model = nominal
    c = cfg.controller
    k = preflight_cache.preflight_key(model, c, "rates", 250.0)
    assert k == preflight_cache.preflight_key(model, c, "rates", 250)          # same inputs, same key
    other_gain = replace(c, baseline=replace(c.baseline, roll_p=c.baseline.roll_p + 1e-9))
    lon = model.axis("longitudinal")
    param = next(iter(lon.params))
    bumped = replace(lon.params[param], value=lon.params[param].value * (1 + 1e-12))
    other_model = replace(model, longitudinal=replace(lon, params={**lon.params, param: bumped}))
    keys = {k, preflight_cache.preflight_key(model, c, "torque", 250.0),
            preflight_cache.preflight_key(model, c, "rates", 500.0),
            preflight_cache.preflight_key(model, other_gain, "rates", 250.0),
            preflight_cache.preflight_key(other_model, c, "rates", 250.0)}
    assert len(keys) == 5


def test_a_stored_result_comes_back_as_computed(cache, nominal):
    cfg, model = nominal
    res = preflight(model, cfg.controller, "rates", 250.0)       # python-control computes it
    key = preflight_cache.preflight_key(model, cfg.controller, "rates", 250.0)
    assert preflight_cache.load(key) is None
    assert preflight_cache.store(key, res)
    assert PreflightResult(**preflight_cache.load(key)) == res
    # an unstable loop's NaN margins survive the round trip too
    bad = PreflightResult(False, False, "roll", math.nan, math.nan, math.nan, math.nan, "UNSTABLE")
    preflight_cache.store("k2", bad)
    back = preflight_cache.load("k2")
    assert back["ok"] is False and math.isnan(back["disk_margin"]) and back["message"] == "UNSTABLE"


def test_a_broken_cache_is_a_miss_never_an_error(cache, tmp_path, monkeypatch):
    res = PreflightResult(True, True, "pitch", 1.0, 55.0, 14.8, 0.048, "ok")
    assert preflight_cache.store("abc", res)
    path = cache / "preflight" / "abc.json"
    path.write_text("{not json")
    assert preflight_cache.load("abc") is None
    path.write_text(json.dumps({"format": 1, "key": "another", "result": asdict(res)}))
    assert preflight_cache.load("abc") is None            # a file under the wrong name
    # a cache that cannot be written (its directory is a file): store says so, nothing raised
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    monkeypatch.setenv("ANTX_OFFBOARD_CACHE", str(blocker))
    assert preflight_cache.store("abc", res) is False
    assert preflight_cache.load("abc") is None


def test_the_cache_directory_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv("ANTX_OFFBOARD_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert preflight_cache.cache_dir() == tmp_path / "antx-offboard"


def test_a_second_flight_takes_the_kept_result_without_python_control(tmp_path):
    # GIVEN an empty cache WHEN the same NDI flight is flown twice (lockstep, bundled emulator)
    env = dict(ENV, ANTX_OFFBOARD_CACHE=str(tmp_path / "cache"))
    exp = short_doublet(tmp_path)
    runs = []
    for i in range(2):
        flight_env = dict(env, PYTHONPROFILEIMPORTTIME="1") if i else env
        p = subprocess.run(fly_cmd("--experiment", exp, "--lockstep", "--no-land", "--json",
                                   "--log-dir", str(tmp_path / f"logs{i}")),
                           capture_output=True, text=True, timeout=180, env=flight_env,
                           stdin=subprocess.DEVNULL, check=False)
        assert p.returncode == 0, p.stderr[-2000:]
        assert json.loads(p.stdout)["outcome"] == "completed"
        runs.append(p.stderr)
    # THEN the first computes it (and keeps it), the second says it took the kept one
    assert "pre-flight analysis: pre-flight: linear rates-stage loop stable" in runs[0]
    assert "kept from an earlier flight" not in runs[0]
    assert "pre-flight analysis (kept from an earlier flight of this model, gains and code): " \
           "pre-flight: linear rates-stage loop stable" in runs[1]
    assert len(list((tmp_path / "cache" / "preflight").glob("*.json"))) == 1
    # ... and never imported python-control nor scipy.signal (-X importtime lists every import)
    imported = {line.rsplit("|", 1)[-1].strip() for line in runs[1].splitlines() if line.startswith("import time:")}
    assert "antx_offboard.runtime.daemon" in imported             # the listing is there
    assert "control" not in imported and "scipy.signal" not in imported
