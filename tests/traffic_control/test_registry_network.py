"""The registry's network sources: params from the plans, a map's checkpoint, a fitted model."""

import numpy as np
import pytest

from traffic_control import registry
from traffic_control.registry import Registration, make, register

PLANS = {"inbound": np.ones((1, 2, 3))}


def _params(plans, path=None):
    """Params from the plans and, for a file source, the file's text."""
    return {"plans": plans, "text": None if path is None else path.read_text()}


def _registered(name, **fields):
    register(
        Registration(
            name,
            None,
            network="traffic_control.baselines:make_max_pressure",
            network_params=f"{__name__}:_params",
            **fields,
        )
    )
    return name


@pytest.fixture
def cleanup():
    added = []
    yield added
    for name in added:
        registry._REGISTRY.pop(name, None)


def test_make__fitted_source_reads_the_model_file(tmp_path, cleanup):
    cleanup.append(_registered("fit_test", network_source="fitted"))
    model = tmp_path / "m.toml"
    model.write_text("fitted")
    controller, params = make("fit_test", plans=PLANS, model=model)
    assert controller.name == "fit_test"
    assert params["text"] == "fitted" and params["plans"] is PLANS


def test_make__network_file_source_needs_its_file(tmp_path, cleanup):
    cleanup.append(
        _registered("ckpt_test", network_source="checkpoint", network_checkpoint="x/{map}.ckpt")
    )
    with pytest.raises(ValueError, match="needs its checkpoint"):
        make("ckpt_test", plans=PLANS)
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        make("ckpt_test", plans=PLANS, checkpoint=tmp_path / "missing.ckpt")
    assert registry.network_checkpoint_path("ckpt_test", "cologne8").parts[-2:] == (
        "x",
        "cologne8.ckpt",
    )


def test_register__file_sources_are_checked():
    with pytest.raises(ValueError, match="network_source"):
        register(Registration("bad", None, network="m:f", network_source="elsewhere"))
    with pytest.raises(ValueError, match="needs its path"):
        register(
            Registration(
                "bad", None, network="m:f", network_source="checkpoint", network_params="m:g"
            )
        )
    with pytest.raises(ValueError, match="needs network_params"):
        register(Registration("bad", None, network="m:f", network_source="fitted"))
