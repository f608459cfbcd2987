"""The network AIF's model, fitted to a map from recorded ticks, cached by content.

`fitted_model(name, scenario)` returns the model file of the map, ``.cache/aif_net/<key>.npz``
(`model_path` says where it is without fitting), the key a hash of everything it depends on (the
map's scenario content and its network and route files' bytes, the behaviour controller, seeds,
detection distance, SUMO version, and every aif_net setting). When it is missing, the ticks are
recorded first (SUMO through the project's pool and driver, the behaviour controller deciding,
RESCO's clean detectors; cached under their own key, so a change of a [model] setting refits from
the same ticks without running SUMO) and the model is fitted (`traffic_control.aif_net_fit`); one
line is printed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from closedloop.driver import run_chunk
from sumo_bridge import SumoPool, signal_plans, sumo_version
from sumo_bridge.resources import cache_dir
from sumo_bridge.scenario import NetworkFiles
from traffic_control import registry
from traffic_control.aif_net import phase_features, write_model_file
from traffic_control.aif_net_config import DEFAULT_CONFIG, AifNetSettings, load_settings
from traffic_control.aif_net_config import settings_dict as _settings_dict
from traffic_control.aif_net_fit import fit_network_model
from traffic_control.network import LaneObs, plan_arrays
from traffic_control.sensor import SensorConfig

CACHE_DIR = cache_dir("aif_net")
FIT_VERSION = 1  # bump when the fit's code changes what it writes
TICK_FIELDS = ("phase", "count", "queue", "approach", "wait")  # FEATURES and the phase


def _digest(*parts: Any) -> str:
    blob = json.dumps(parts, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:24]


def data_facts(scenario, settings: AifNetSettings, detection_m: float) -> dict[str, Any]:
    """What the recorded ticks depend on."""
    files = []
    if isinstance(scenario.network, NetworkFiles):
        for p in (scenario.network.net_file, *scenario.network.route_files):
            files.append(hashlib.sha256(Path(p).read_bytes()).hexdigest())
    fit = settings.fit
    return {
        "map": scenario.name,
        "scenario": scenario.content_hash(),
        "files": files,
        "behaviour": fit.behaviour,
        "seeds": list(fit.seeds),
        "duration_s": fit.duration_s,
        "detection_m": detection_m,
        "disturbances": "S0",
        "sumo": sumo_version(),
    }


def record_ticks(scenario, settings: AifNetSettings, detection_m: float) -> list[dict]:
    """Per seed the delivered ticks (`SumoPool.ticks`: (T, L, N) lane fields, (T, L) phase) of
    the behaviour controller on the map, S0 (clean detectors), one worker per seed."""
    fit = settings.fit
    sc = scenario.with_disturbances("S0")
    max_time = None
    if fit.duration_s > 0:
        max_time = float(sc.simulation.begin) + fit.duration_s
    plans = plan_arrays(signal_plans(sc))
    controller, params = registry.make(fit.behaviour, plans=plans)
    controller = dataclasses.replace(controller, detection_m=detection_m)
    seeds = [int(s) for s in fit.seeds]
    with SumoPool(sc, workers=len(seeds), max_time=max_time) as pool:
        outs = run_chunk(pool, controller, params, seeds, SensorConfig())
        failed = [o.seed for o in outs if o.summary.failed]
        if failed:
            raise RuntimeError(f"aif_net fit on {scenario.name}: runs of seeds {failed} failed")
        return [{f: np.asarray(pool.ticks(r)[f]) for f in TICK_FIELDS} for r in range(len(seeds))]


def fit_arrays(plans, ticks: list[dict], settings: AifNetSettings) -> dict[str, np.ndarray]:
    """The fitted arrays of a map (`aif_net_fit.fit_network_model`) from recorded ticks, with the
    lights' yellow tables (L, P, P)."""
    import jax

    arrays = plan_arrays(plans)
    inbound = np.asarray(arrays.inbound)
    served = ((inbound > 0) & np.asarray(arrays.lane_mask)[:, None, :]).astype(np.float64)
    valid = np.asarray(arrays.valid, bool) & (served.sum(axis=-1) > 0)
    names = tuple(settings.fit.features)
    feats = jax.vmap(jax.vmap(lambda s, o: phase_features(s, o, names), in_axes=(0, 0)),
                     in_axes=(None, 0))  # fmt: skip
    features, counts, phases = [], [], []
    for t in ticks:
        obs = LaneObs(phase=t["phase"], count=t["count"], queue=t["queue"],
                      approach=t["approach"], wait=t["wait"], speed=t["wait"] * 0,
                      bus=t["count"] * 0, out_queue=t["count"][..., :1] * 0)  # fmt: skip
        f = np.asarray(feats(served, obs))  # (T, L, P, O)
        features.append(f)
        label = np.asarray(t[settings.fit.label], np.float64)
        counts.append(np.einsum("lpn,tln->tlp", served, label))
        phases.append(np.asarray(t["phase"]))
    n_l, n_p = valid.shape
    yellow = np.zeros((n_l, n_p, n_p), bool)
    for l, pl in enumerate(plans):
        y = np.asarray(pl.yellows)
        yellow[l, : y.shape[0], : y.shape[1]] = y >= 0
    label = settings.fit.label
    count_dim = names.index(label) if label in names else None
    out = fit_network_model(features, counts, phases, valid, yellow, settings.fit, count_dim)
    out["yellow"] = yellow
    return out


def _keys(
    scenario, settings: AifNetSettings, detection_m: float
) -> tuple[dict[str, Any], str, dict[str, Any], str]:
    """(data facts, data key, settings dict, model key): what the file names are made of."""
    facts = data_facts(scenario, settings, detection_m)
    data_key = _digest(facts)
    sdict = _settings_dict(settings)
    return facts, data_key, sdict, _digest(data_key, sdict, FIT_VERSION)


def _settings(settings: AifNetSettings | str | Path | None) -> AifNetSettings:
    if isinstance(settings, AifNetSettings):
        return settings
    return load_settings(settings or DEFAULT_CONFIG)


def model_path(
    name: str,
    scenario,
    *,
    settings: AifNetSettings | str | Path | None = None,
    cache_dir: str | Path | None = None,
    detection_m: float | None = None,
) -> Path:
    """Where the fitted model file of ``name`` on ``scenario``'s map is (or will be, once
    `fitted_model` fits it): no SUMO, only the files' bytes hashed. ``detection_m``: the
    controller's (default: its registration's)."""
    if detection_m is None:
        detection_m = registry.registration(name).detection_m
    key = _keys(scenario, _settings(settings), detection_m)[3]
    return Path(cache_dir or CACHE_DIR) / f"{key}.npz"


def fitted_model(
    name: str,
    scenario,
    *,
    settings: AifNetSettings | str | Path | None = None,
    cache_dir: str | Path | None = None,
) -> Path:
    """The fitted model file of ``name`` on ``scenario``'s map, fitted first if not cached (runs
    SUMO when its ticks are not cached either)."""
    settings = _settings(settings)
    cache = Path(cache_dir or CACHE_DIR)
    cache.mkdir(parents=True, exist_ok=True)
    detection_m = registry.registration(name).detection_m
    facts, data_key, sdict, key = _keys(scenario, settings, detection_m)
    path = cache / f"{key}.npz"
    if path.is_file():
        return path
    ticks_path = cache / f"ticks-{data_key}.npz"
    if ticks_path.is_file():
        with np.load(ticks_path) as z:
            runs = int(z["runs"])
            ticks = [{f: z[f"{i}_{f}"] for f in TICK_FIELDS} for i in range(runs)]
        how = "from cached ticks"
    else:
        fit = settings.fit
        print(
            f"aif_net: recording {scenario.name} under {fit.behaviour}, seeds "
            f"{list(fit.seeds)}, to fit its model (once; cached in {cache})",
            flush=True,
        )
        ticks = record_ticks(scenario, settings, detection_m)
        flat = {f"{i}_{f}": t[f] for i, t in enumerate(ticks) for f in TICK_FIELDS}
        tmp = ticks_path.with_suffix(".tmp.npz")
        np.savez(tmp, runs=np.asarray(len(ticks)), **flat)
        tmp.replace(ticks_path)
        how = "from new ticks"
    plans = signal_plans(scenario)
    arrays = fit_arrays(plans, ticks, settings)
    meta = {
        **facts,
        "settings": sdict,
        "fit_version": FIT_VERSION,
        "lights": [p.tls_id for p in plans],
        "edges": arrays["edges"].tolist(),
        "samples": int(arrays["samples"]),
        "ticks": [len(t["phase"]) for t in ticks],
    }
    write_model_file(path, arrays, meta)
    print(f"aif_net: fitted {scenario.name} ({how}, {meta['samples']} samples) -> {path}")
    return path
