"""A checkpoint that loads is checked against itself, its parameters, the target and the rig:
every checkpoint a campaign writes passes (every preset, classical too), every damaged one is
refused naming its field, and load_state raises nothing but ValueError whatever its metadata holds."""
from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import road_like_target


def _facts(target: np.ndarray, rig, config):
    from ilc_drivefile.core.campaign.validate import CampaignFacts
    return CampaignFacts(target_samples=target.shape[0], response_channels=len(rig.response_channels),
                         drive_channels=len(rig.drive_channels), sample_rate=rig.sample_rate,
                         lead_s=config.scales(rig.sample_rate).lead_s)


def _extra(rig) -> dict:
    return {"parameters": {}, "target_sha256": "0" * 64, "campaign_id": "test",
            "rig": {"name": rig.name, "model": rig.name, "kernel": "c", "drive_channels": list(rig.drive_channels),
                    "response_channels": list(rig.response_channels), "sample_rate": rig.sample_rate}}


class _Saver:
    """Writes every checkpoint of a campaign to its own file."""

    def __init__(self, root: Path, config, extra) -> None:
        self.root, self.config, self.extra, self.paths = root, config, extra, []

    def checkpoint(self, state) -> None:
        from ilc_drivefile.core.campaign.checkpoint import save_state
        path = self.root / f"cp{len(self.paths):02d}.npz"
        save_state(path, state, self.config, self.extra)
        self.paths.append(path)


def _check_all(paths, target, rig, expected) -> None:
    from ilc_drivefile.core.campaign import load_state
    from ilc_drivefile.core.campaign.validate import check_checkpoint, check_checkpoint_against, check_same_config
    for path in paths:
        state, config, extra = load_state(path)
        check_checkpoint(state, config, extra)
        check_checkpoint_against(state, config, _facts(target, rig, config))
        check_same_config(config, expected)


@pytest.mark.parametrize("variant", ["classical", "paper", "safe", "adaptive", "fast", "complex-band"])
def test_every_checkpoint_a_campaign_writes_passes(variant, tmp_path):
    from ilc_drivefile.core.campaign import run_campaign
    from ilc_drivefile.parameters import settings_from_values
    from rig_sim.core.registry import make_rig
    values = {"method": "classical"} if variant == "classical" else {"variant": variant}
    cfg = settings_from_values({**values, "identification_s": 16.0, "nfft": 256, "max_iterations": 4,
                                "tolerance_pct": 0.01}).config
    rig = make_rig("suspension", seed=1)
    target = road_like_target(6.0)
    saver = _Saver(tmp_path, cfg, _extra(rig))
    result = run_campaign(rig, target, cfg, saver)
    assert result.failure is None and len(saver.paths) >= 5
    _check_all(saver.paths, target, rig, cfg)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A checkpoint after the second iteration of a default campaign, and its campaign."""
    from ilc_drivefile.core.campaign import CampaignConfig, run_campaign
    from rig_sim.core.registry import make_rig
    root = tmp_path_factory.mktemp("good")
    cfg = CampaignConfig(identification_s=16.0, nfft=256, max_iterations=2, tolerance_pct=0.01)
    rig = make_rig("suspension", seed=1)
    target = road_like_target(6.0)
    saver = _Saver(root, cfg, _extra(rig))
    run_campaign(rig, target, cfg, saver)
    return {"path": saver.paths[-2], "target": target, "rig": rig, "config": cfg}


def _rewrite(src: Path, dst: Path, arrays=None, meta=None) -> Path:
    """A copy of checkpoint ``src`` with some arrays replaced and its metadata changed by ``meta``."""
    with np.load(src, allow_pickle=False) as npz:
        data = {k: npz[k] for k in npz.files}
    m = json.loads(data["meta.json"].tobytes().decode("utf-8"))
    if meta is not None:
        meta(m)
    data.update(arrays or {})
    data["meta.json"] = np.frombuffer(json.dumps(m).encode("utf-8"), dtype=np.uint8)
    np.savez(dst, **data)
    return dst


def _refused(path, good) -> str:
    from ilc_drivefile.core.campaign import load_state
    from ilc_drivefile.core.campaign.validate import check_checkpoint, check_checkpoint_against
    with pytest.raises(ValueError) as info:
        state, config, extra = load_state(path)
        check_checkpoint(state, config, extra)
        check_checkpoint_against(state, config, _facts(good["target"], good["rig"], good["config"]))
    text = str(info.value)
    assert "\n" not in text
    return text


def _set(path: str, value):
    def edit(m):
        *head, last = path.split(".")
        d = m
        for k in head:
            d = d[int(k)] if isinstance(d, list) else d[k]
        d[int(last) if isinstance(d, list) else last] = value
    return edit


CASES = [
    ({"drive": np.zeros((100, 3))}, None, "drive: shape (100, 3)"),
    ({"drive": np.zeros((1, 1))[:0]}, None, "drive"),
    ({"response": np.full((2048, 3), np.nan)}, None, "response"),
    ({"estimate.frf": np.zeros((129, 3, 2), complex)}, None, "estimate.frf"),
    ({"estimate.coherence": np.full((129, 3), 7.0)}, None, "estimate.coherence"),
    ({"memory.step.gains": np.array([np.inf + 0j])}, None, "memory.step.gains"),
    ({"memory.window-gains.gain": np.ones((5, 3, 2, 2))}, None, "memory.window-gains.gain"),
    ({"memory.nonlinearity-gate.index": np.array(["a", "b"])}, None, "memory.nonlinearity-gate.index"),
    ({"memory.secant.coef": np.ones(3)}, None, "memory.secant"),
    (None, _set("extra.rig.sample_rate", "256"), "extra.rig.sample_rate"),
    (None, _set("extra.parameters", ["method"]), "extra.parameters"),
    (None, _set("extra.campaign_id", 7), "extra.campaign_id"),
    (None, _set("iteration", "2"), "iteration"),
    (None, _set("iteration", 5), "iteration"),
    (None, _set("phase", "flying"), "phase"),
    (None, _set("converged", 1), "converged"),
    (None, _set("playouts.iteration", -1), "playouts.iteration"),
    (None, _set("playouts.bogus", 1), "playouts"),
    (None, _set("history.0.k", "zero"), "history[0].k"),
    (None, _set("history.1.rms_error_pct", [1.0]), "history[1].rms_error_pct"),
    (None, _set("history.1.playouts.iteration", 99), "history[1].playouts"),
    (None, _set("history.1", 3), "history[1]"),
    (None, _set("memory.step.attempts", "one"), "memory.step.attempts"),
    (None, _set("memory.step.planned", 0), "memory.step.planned"),
    (None, _set("memory.step.err_old", [1, 2]), "memory.step.err_old"),
    (None, _set("rng_state", {"bit_generator": "nope"}), "rng_state"),
    (None, _set("estimate_averages", "many"), "checkpoint"),
    (None, _set("memory", {"step": {"no_such_field": 1}}), "memory.step"),
    (None, _set("memory", {"no_such_part": {}}), "memory.no_such_part"),
    (None, _set("history", {"k": 0}), "history"),
]


@pytest.mark.parametrize("arrays,meta,needle", CASES)
def test_a_loadable_but_wrong_checkpoint_is_refused_naming_the_field(good, tmp_path, arrays, meta, needle):
    path = _rewrite(good["path"], tmp_path / "bad.npz", arrays, meta)
    assert needle in _refused(path, good)


@pytest.mark.slow
def test_load_state_raises_only_value_errors_whatever_the_metadata_holds(good, tmp_path):
    """Every metadata field replaced by values of every other type: ValueError or a state the
    checks then accept or refuse with a ValueError -- never another exception."""
    from ilc_drivefile.core.campaign import load_state
    from ilc_drivefile.core.campaign.validate import check_checkpoint, check_checkpoint_against
    with np.load(good["path"], allow_pickle=False) as npz:
        meta = json.loads(npz["meta.json"].tobytes().decode("utf-8"))

    def paths(d, prefix=""):
        for k, v in (d.items() if isinstance(d, dict) else enumerate(d)):
            p = f"{prefix}{k}"
            yield p
            if isinstance(v, (dict, list)) and p.count(".") < 3:
                yield from paths(v, p + ".")

    tried = 0
    for p in list(paths(meta)):
        for value in (None, "x", -1, 2.5, True, [], {}, [1, "a"]):
            path = _rewrite(good["path"], tmp_path / "fuzz.npz", meta=_set(p, value))
            try:
                state, config, extra = load_state(path)
                check_checkpoint(state, config, extra)
                check_checkpoint_against(state, config, _facts(good["target"], good["rig"], good["config"]))
            except ValueError as exc:
                assert "\n" not in str(exc)
            tried += 1
    assert tried > 500


def test_a_checkpoint_of_another_configuration_is_refused(good):
    from dataclasses import replace
    from ilc_drivefile.core.campaign import load_state
    from ilc_drivefile.core.campaign.validate import CheckpointError, check_same_config
    _, config, _ = load_state(good["path"])
    check_same_config(config, good["config"])
    with pytest.raises(CheckpointError, match="config.tolerance_pct"):
        check_same_config(config, replace(good["config"], tolerance_pct=2.0))


def test_garbage_in_the_npz_is_a_value_error(good, tmp_path):
    from ilc_drivefile.core.campaign import load_state
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("meta.json.npy", b"\x93NUMPY garbage")
    (tmp_path / "z.npz").write_bytes(buf.getvalue())
    with pytest.raises(ValueError):
        load_state(tmp_path / "z.npz")
