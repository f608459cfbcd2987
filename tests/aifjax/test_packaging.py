"""The core installs alone: the wheel built from the repository root requires only JAX and NumPy
(lower bounds, no upper cap on Python), packages neither the entry points nor the measurement code
nor the tests, and ``import aifjax`` loads nothing of the traffic application or its pins.

The wheel is built offline from a copy of the tracked files, with the test environment's own
setuptools (no build isolation, no index). Where that setuptools cannot make wheels (before 70.1,
without the ``wheel`` package), the same metadata is read from ``egg_info``: its requires.txt is
what bdist_wheel writes as Requires-Dist, its top_level.txt the wheel's top-level packages.
"""

import re
import shutil
import subprocess
import sys
import zipfile
from email.parser import Parser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CORE_DEPENDENCIES = {"jax", "jaxlib", "numpy"}
NOT_PACKAGED = {"benchmarks", "perf", "tests"}
NOT_IMPORTED = (
    "sumolib", "libsumo", "traci", "sumo", "sumo_rl", "pandas", "pyarrow", "flax", "optax",
    "msgspec", "tomli_w", "matplotlib", "tqdm", "gymnasium", "pettingzoo", "ray", "torch",
    "pymdp", "traffic_control", "sumo_bridge", "closedloop", "benchmarks", "perf",
)  # fmt: skip


def _source_copy(dest: Path) -> Path:
    """The tracked files the build reads, copied so that no build output lands in the checkout."""
    files = subprocess.run(
        ["git", "ls-files", "-z", "pyproject.toml", "README.md", "*.py", "*.toml", "*.json"],
        cwd=ROOT, capture_output=True, check=True,
    ).stdout.decode().split("\0")  # fmt: skip
    for name in filter(None, files):
        if (ROOT / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, dest / name)
    return dest


def _can_build_wheels() -> bool:
    probes = ("from setuptools.command.bdist_wheel import bdist_wheel", "import wheel")
    return any(
        subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0
        for probe in probes
    )


def _from_wheel(src: Path, out: Path) -> tuple[str, list[str], set[str]]:
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
         "-q", "-w", str(out), str(src)],
        check=True, capture_output=True,
    )  # fmt: skip
    (wheel,) = out.glob("aifjax-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        (meta_name,) = [n for n in names if n.endswith(".dist-info/METADATA")]
        meta = Parser().parsestr(zf.read(meta_name).decode())
    base = [r for r in meta.get_all("Requires-Dist", []) if "extra ==" not in r]
    tops = {n.split("/")[0] for n in names if "/" in n and ".dist-info/" not in n}
    return meta.get("Requires-Python", ""), base, tops


def _from_egg_info(src: Path, out: Path) -> tuple[str, list[str], set[str]]:
    out.mkdir()
    subprocess.run(
        [sys.executable, "-W", "ignore", "-c", "from setuptools import setup; setup()", "-q",
         "egg_info", "--egg-base", str(out)],
        cwd=src, check=True, capture_output=True,
    )  # fmt: skip
    (info,) = out.glob("aifjax.egg-info")
    meta = Parser().parsestr((info / "PKG-INFO").read_text())
    requires = (info / "requires.txt").read_text().split("\n\n")[0]  # before the first [extra]
    base = [r for r in requires.splitlines() if r.strip() and not r.startswith("[")]
    tops = set((info / "top_level.txt").read_text().split())
    return meta.get("Requires-Python", ""), base, tops


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(Requires-Python, Requires-Dist without extras, top-level packages) of the wheel."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = _source_copy(tmp / "src")
    if _can_build_wheels():
        return _from_wheel(src, tmp / "out")
    return _from_egg_info(src, tmp / "egg")


def test_wheel__requires_only_jax_and_numpy_with_lower_bounds(built):
    _, requires, _ = built
    names = {re.match(r"[A-Za-z0-9_.-]+", r).group(0).lower() for r in requires}
    assert names and names <= CORE_DEPENDENCIES, requires
    assert {"jax", "numpy"} <= names, requires
    for req in requires:
        assert ">=" in req and "==" not in req and "<" not in req.replace("<=", ""), req


def test_wheel__requires_python_has_no_upper_cap(built):
    requires_python, _, _ = built
    assert requires_python.startswith(">="), requires_python
    assert "<" not in requires_python and "==" not in requires_python, requires_python


def test_wheel__packages_neither_entry_points_nor_measurement_code_nor_tests(built):
    _, _, tops = built
    assert "aifjax" in tops
    assert not tops & NOT_PACKAGED, sorted(tops)


def test_import__loads_no_application_module_and_flips_no_jax_flag():
    code = (
        "import jax, sys; before = (jax.config.jax_enable_x64, jax.config.jax_numpy_rank_promotion)"
        "\nimport aifjax"
        "\nafter = (jax.config.jax_enable_x64, jax.config.jax_numpy_rank_promotion)"
        "\nprint(before == after); print(' '.join(sorted(sys.modules)))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout.splitlines()
    assert out[0] == "True"  # importing the library changes no global JAX setting
    modules = out[1].split()
    assert "aifjax" in modules
    loaded = sorted({m for m in modules if m.split(".")[0] in NOT_IMPORTED})
    assert not loaded, loaded
