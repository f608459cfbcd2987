"""The config layer: one reader, one decoder, one error "file: field: what"."""

from typing import Annotated

import msgspec
import pytest

from sumo_bridge.config import ConfigError, MissingConfig, decode, fail, read_toml


class _Inner(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    n: Annotated[int, msgspec.Meta(ge=1)] = 1


class _Outer(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    name: str
    items: tuple[_Inner, ...] = ()


def test_decode__errors_read_file_field_what():
    assert decode({"name": "x", "items": [{"n": 2}]}, _Outer, "f.toml") == _Outer("x", (_Inner(2),))
    with pytest.raises(ConfigError, match=r"^f\.toml: items\[0\]\.n: Expected `int` >= 1$") as e:
        decode({"name": "x", "items": [{"n": 0}]}, _Outer, "f.toml")
    assert (e.value.source, e.value.field) == ("f.toml", "items[0].n")
    with pytest.raises(ConfigError, match=r"^f\.toml: Object missing required field `name`$"):
        decode({}, _Outer, "f.toml")
    with pytest.raises(ConfigError, match=r"^f\.toml: items\[0\]: Object contains unknown field"):
        decode({"name": "x", "items": [{"m": 1}]}, _Outer, "f.toml")


def test_decode__strict_and_nested_at_the_given_path():
    with pytest.raises(ConfigError, match=r"^f\.toml: a\.b\.n: Expected `int`, got `bool`$"):
        decode({"n": True}, _Inner, "f.toml", "a.b")
    with pytest.raises(ConfigError, match=r"^f\.toml: a\[0\]: Expected `object`"):
        decode([1], tuple[_Inner, ...], "f.toml", "a")


def test_read_toml__missing_and_invalid_files_are_named(tmp_path):
    (tmp_path / "ok.toml").write_text("a = 1\n")
    assert read_toml(tmp_path / "ok.toml") == {"a": 1}
    with pytest.raises(MissingConfig, match=r"none\.toml: model file not found") as e:
        read_toml(tmp_path / "none.toml", "model")
    assert isinstance(e.value, FileNotFoundError) and isinstance(e.value, ValueError)
    (tmp_path / "bad.toml").write_text("[a\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        read_toml(tmp_path / "bad.toml")


def test_fail__without_a_field():
    assert str(fail("f", "", "what")) == "f: what" and str(fail("f", "x", "w")) == "f: x: w"
