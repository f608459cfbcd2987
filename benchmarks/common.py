"""Transitional: the controller lookup by model file until the registry replaces it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from aifjax.traffic.controller import Controller, get_controller
from aifjax.traffic.model_file import PAPER_MODEL, load_model
from aifjax.traffic.rule_based import RuleBasedParams

REPO_ROOT = Path(__file__).resolve().parents[1]


def controller_and_params(
    name: str, model_path: str | Path = PAPER_MODEL
) -> tuple[Controller, Any]:
    """The controller ``name`` with its mode settings from the model file, and its params."""
    if name in ("rule_based", "rule_based_fixed"):
        return get_controller(name), RuleBasedParams()
    if name not in ("aif_reference", "aif"):
        raise ValueError(
            f"controller {name!r} has no params in a model file (use rule_based, "
            "rule_based_fixed, aif_reference or aif)"
        )
    spec = load_model(model_path)
    if name == "aif_reference":
        return get_controller(name, horizon=spec.reference.horizon), spec.model
    p = spec.paper
    options = dict(horizon=p.horizon, depth=p.depth, rescale=p.rescale, mi_estimator=p.mi_estimator)
    return get_controller(name, **options), spec.model
