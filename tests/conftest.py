"""Suite-wide strictness, the two test tiers, JAX's compilation cache and shared fixtures.

Strictness follows STYLE.md: rank promotion raises, warnings are errors (pyproject), and float64 is
available (the reference-compatible AIF mode needs it; float32 tests ask for it explicitly).

Tiers. `make test` runs everything; `make test-fast` deselects three markers, which this file
applies at collection by what a test uses (never by hand), following the test function, its
fixtures and the project code they call (`_Reach`):
  sumo        it starts a real SUMO pool (reaches sumo_bridge's SumoPool);
  subprocess  it runs a command as a subprocess (test code using `subprocess` or `sys.executable`);
  slow        a long replay: it replays a published trace file itself (asks for `reference_dir`
              and reaches closedloop.traces.read_traces), not a fixture's few seeds.
The reach is a static over-approximation (a test that calls an entry point only to see it refuse
bad arguments is marked as if it ran); a test the rules miss that starts a pool anyway fails in
the fast tier (`_fast_tier_guard`), naming the rule to extend.

Hypothesis: `--hypothesis-profile=fast` (make test-fast) caps every property test's examples at
the profile's, its own settings included; the full tier runs each test's own number.

JAX's persistent compilation cache lives in .cache/jax-tests (or $AIFJAX_CACHE/jax-tests), with
every program cached however small or quick to compile; the environment variables carry it to the
commands the tests run as subprocesses.
"""

import functools
import importlib
import inspect
import json
import os
import signal
import subprocess
import sys
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
JAX_CACHE = Path(os.environ.get("AIFJAX_CACHE", ROOT / ".cache")).resolve() / "jax-tests"
for _name, _value in (
    ("JAX_COMPILATION_CACHE_DIR", str(JAX_CACHE)),
    ("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0"),
    ("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0"),
):
    os.environ.setdefault(_name, _value)

import jax  # noqa: E402  (after the environment it reads)
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
if os.environ["JAX_COMPILATION_CACHE_DIR"]:  # set empty, the cache is off
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

settings.register_profile("fast", max_examples=5)

# A suite started in the background by a non-interactive shell (`make test &`, nohup) inherits
# SIGINT ignored, and so would every command it starts; the interrupt tests need the default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

SHARED_DIR = (ROOT.parent / "shared").resolve()
REFERENCE_DIR = SHARED_DIR / "reference"
RESCO_DIR = SHARED_DIR / "resco"
RESCO_MAPS = ("cologne1", "cologne3", "cologne8", "ingolstadt1", "ingolstadt7", "ingolstadt21",
              "grid4x4", "arterial4x4")  # fmt: skip
TIER_MARKERS = ("sumo", "subprocess", "slow")


def _shared(path: Path) -> Path:
    """A folder of `../shared`: fails (not skips) under CI when the data is missing."""
    if not path.is_dir():
        message = f"shared data not found at {path}"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(message + " (CI=true: the shared data is required)")
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """`../shared/reference`: the published implementation's data."""
    return _shared(REFERENCE_DIR)


@pytest.fixture(scope="session")
def resco_dir() -> Path:
    """`../shared/resco`: RESCO's maps and signal table."""
    return _shared(RESCO_DIR)


@pytest.fixture(scope="session")
def resco_table(resco_dir) -> dict:
    """RESCO's signal table (`resco_signals.json`)."""
    return json.loads((resco_dir / "resco_signals.json").read_text())


# -- the tiers -----------------------------------------------------------------------------------

PROJECT = ("aifjax", "traffic_control", "sumo_bridge", "closedloop", "benchmarks", "perf", "tests")


def _ours(obj) -> bool:
    module = obj.__name__ if isinstance(obj, types.ModuleType) else getattr(obj, "__module__", "")
    return isinstance(module, str) and module.split(".")[0] in PROJECT


def _is_pool(obj) -> bool:
    return (
        isinstance(obj, type)
        and obj.__name__ == "SumoPool"
        and obj.__module__.split(".")[0] == "sumo_bridge"
    )


def _is_read_traces(obj) -> bool:
    return getattr(obj, "__module__", None) == "closedloop.traces" and (
        getattr(obj, "__name__", None) == "read_traces"
    )


def _codes(code: types.CodeType):
    """A code object and the ones nested in it (lambdas, comprehensions, inner functions)."""
    yield code
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            yield from _codes(const)


def _functions(obj) -> list[types.FunctionType]:
    """The plain functions behind `obj`: itself, its `__wrapped__`, a partial's, a class's
    methods (its project bases' included)."""
    if isinstance(obj, functools.partial):
        obj = obj.func
    if isinstance(obj, types.FunctionType):
        return [obj, *([inspect.unwrap(obj)] if hasattr(obj, "__wrapped__") else [])]
    if isinstance(obj, type):
        out = []
        for klass in obj.__mro__:
            if not _ours(klass):
                continue
            for value in vars(klass).values():
                if isinstance(value, (staticmethod, classmethod)):
                    value = value.__func__
                elif isinstance(value, property):
                    value = value.fget
                if isinstance(value, types.FunctionType):
                    out.append(value)
        return out
    return []


class _Reach:
    """What a function can reach, statically: the global names its code uses, resolved in its
    module (a module's attributes by the names used beside it, containers by their functions),
    followed into project code. Records a pool, read_traces, and subprocess use in test code."""

    def __init__(self):
        self._memo: dict[types.FunctionType, frozenset[str]] = {}

    def __call__(self, fn: types.FunctionType) -> frozenset[str]:
        if fn in self._memo:
            return self._memo[fn]
        self._memo[fn] = frozenset()  # a cycle adds nothing new
        names = {n for code in _codes(fn.__code__) for n in code.co_names}
        in_tests = fn.__module__.split(".")[0] == "tests"
        found: set[str] = set()
        objs = []
        for name in names:
            if name in fn.__globals__:
                objs.append(fn.__globals__[name])
            elif name in sys.modules and name.split(".")[0] in PROJECT:  # `import a.b` inside
                objs.append(sys.modules[name])
        for obj in list(objs):
            if isinstance(obj, types.ModuleType):
                if in_tests and (obj is subprocess or (obj is sys and "executable" in names)):
                    found.add("subprocess")
                if _ours(obj):
                    objs.extend(getattr(obj, n) for n in names if hasattr(obj, n))
        for obj in objs:
            if _is_pool(obj):
                found.add("sumo")
                continue
            if _is_read_traces(obj):
                found.add("read_traces")
            if isinstance(obj, dict):
                candidates = list(obj.values())
            elif isinstance(obj, (list, tuple)):
                candidates = list(obj)
            else:
                candidates = [obj]
            for candidate in candidates:
                if isinstance(candidate, types.ModuleType) or not _ours(candidate):
                    continue
                for f in _functions(candidate):
                    found |= self(f)
        self._memo[fn] = frozenset(found)
        return self._memo[fn]


def _uses(item: pytest.Item, reach: _Reach) -> set[str]:
    """What the test's function and its fixtures reach."""
    fn = getattr(item, "function", None)
    roots = _functions(fn) if fn is not None else []
    inner = getattr(getattr(fn, "hypothesis", None), "inner_test", None)
    if inner is not None:
        roots += _functions(inner)
    info = getattr(item, "_fixtureinfo", None)
    for defs in info.name2fixturedefs.values() if info else ():
        for fixture in defs:
            if _ours(fixture.func):
                roots += _functions(fixture.func)
    found: set[str] = set()
    for root in roots:
        found |= reach(root)
    if "read_traces" in found and "reference_dir" in (info.argnames if info else ()):
        found.add("slow")
    return found & set(TIER_MARKERS)


def pytest_collection_modifyitems(config, items):
    reach = _Reach()
    fast = config.getoption("hypothesis_profile", None) == "fast"
    for item in items:
        for marker in sorted(_uses(item, reach)):
            item.add_marker(marker)
        own = getattr(getattr(item, "function", None), "_hypothesis_internal_use_settings", None)
        if fast and own is not None and own.max_examples > settings.default.max_examples:
            item.function._hypothesis_internal_use_settings = settings(
                own, max_examples=settings.default.max_examples
            )


def _fast_tier(config) -> bool:
    return "not sumo" in (config.option.markexpr or "")


@pytest.fixture(autouse=True)
def _fast_tier_guard(request, monkeypatch):
    """In the fast tier, a test the rules left unmarked may not start a SUMO pool."""
    pool = None
    if _fast_tier(request.config):
        try:
            pool = importlib.import_module("sumo_bridge.pool").SumoPool
        except Exception:  # a bridge that does not import fails in its own tests
            pass
    if pool is None:
        yield
        return

    def refuse(self, *args, **kwargs):
        raise AssertionError(
            f"{request.node.nodeid} starts a real SUMO pool but is not marked `sumo`: extend "
            "the rules in tests/conftest.py (_Reach) so they see how it reaches SumoPool"
        )

    monkeypatch.setattr(pool, "__init__", refuse)
    yield
