"""An environment's options, with sumo-rl 1.4.5's names where it has them, checked at construction,
and the scenario they select (a map by name, or a user's net_file and route_file).

Conventions: "project" (a scenario by name: RESCO's greens, yellows and measures, the scenario's
decision step and yellow unless given) or "sumo-rl" (given net_file and route_file: sumo-rl's phase
building, stepping, SUMO options, observation and rewards; sumo_bridge.env.sumorl). Either can be
asked for with `conventions=`.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sumo_bridge.env.functions import OBSERVATIONS, REWARDS
from sumo_bridge.netscenario import user_network
from sumo_bridge.scenario import NetworkFiles, Scenario, load_scenario

CONVENTIONS = ("project", "sumo-rl")
# sumo-rl keyword arguments accepted and honoured, and those accepted only at their defaults
_UNSUPPORTED = {
    "use_gui": False,
    "render_mode": None,
    "out_csv_name": None,
    "virtual_display": None,
}
MAX_SEED = 2**31 - 1


class EnvError(RuntimeError):
    """An environment used wrongly or broken underneath (a dead worker); the message says which."""


@dataclass(frozen=True)
class EnvOptions:
    """Everything an environment is built from (see parallel_env's docstring for each)."""

    name: str | None = None
    net_file: str | None = None
    route_file: str | None = None
    disturbances: str = "S0"
    conventions: str | None = None  # None: "project" by name, "sumo-rl" for net_file/route_file
    begin_time: float | None = None
    num_seconds: float | None = None
    delta_time: int | None = None
    yellow_time: int | None = None
    min_green: int = 5
    max_green: int = 50  # accepted and ignored, as sumo-rl ignores it
    reward_fn: str | Callable = "diff-waiting-time"
    observation_fn: str | Callable = "sumo-rl"
    observation_space: Any = None  # the Box of a callable observation (else inferred)
    sumo_seed: int | str = 0  # the seed of the first reset() without one; "random" as sumo-rl
    time_to_teleport: float = -1
    max_depart_delay: float = -1
    waiting_time_memory: int = 1000
    additional_sumo_cmd: str | None = None
    sumo_warnings: bool = True  # accepted; workers never print SUMO's warnings
    fixed_ts: bool = False  # the net's own programs run; actions are ignored
    add_system_info: bool = True  # accepted (sumo-rl's info dicts are not reproduced)
    add_per_agent_info: bool = True
    detection_m: float = 200.0  # the project's measures' detection distance
    padded: bool = False  # identical padded spaces and an action mask, for parameter sharing
    timeout_s: float = 60.0  # a worker silent this long is dead

    @property
    def mode(self) -> str:
        if self.conventions is not None:
            return self.conventions
        return "sumo-rl" if self.name is None else "project"


def make_options(name: str | None, disturbances: str, kwargs: dict[str, Any]) -> EnvOptions:
    """EnvOptions from parallel_env's arguments; unknown or unsupported ones are errors."""
    known = set(EnvOptions.__dataclass_fields__) - {"name", "disturbances"}
    if kwargs.pop("single_agent", False):
        raise EnvError("single_agent: use sumo_bridge.env.gym_env, the Gymnasium form")
    for key, default in _UNSUPPORTED.items():
        if key in kwargs:
            if kwargs.pop(key) != default:
                raise EnvError(f"{key}: not supported by sumo_bridge.env (rendering and CSV "
                               "output are sumo-rl features it does not have)")  # fmt: skip
    obs_class = kwargs.pop("observation_class", None)
    if obs_class is not None:
        if getattr(obs_class, "__name__", "") != "DefaultObservationFunction":
            raise EnvError(
                "observation_class: only sumo-rl's DefaultObservationFunction is accepted; pass "
                "observation_fn='sumo-rl' | 'drq' | 'mplight' or a callable on a light's tick"
            )
        kwargs.setdefault("observation_fn", "sumo-rl")
    unknown = sorted(set(kwargs) - known)
    if unknown:
        raise EnvError(f"unknown option {unknown[0]!r}; options: {sorted(known)}")
    opts = EnvOptions(name=name, disturbances=disturbances, **kwargs)
    _check(opts)
    return opts


def _check(o: EnvOptions) -> None:
    if o.name is None and (o.net_file is None or o.route_file is None):
        raise EnvError("give a scenario name ('resco/<map>', 'paper') or both net_file and "
                       "route_file")  # fmt: skip
    if o.name is not None and (o.net_file is not None or o.route_file is not None):
        raise EnvError("give a scenario name or net_file/route_file, not both")
    if o.mode not in CONVENTIONS:
        raise EnvError(f"conventions: expected one of {CONVENTIONS}, got {o.conventions!r}")
    if isinstance(o.reward_fn, str) and o.reward_fn not in REWARDS:
        raise EnvError(f"reward_fn: unknown {o.reward_fn!r}; known: {sorted(REWARDS)} or a "
                       "callable (tick, prev) -> float")  # fmt: skip
    if isinstance(o.observation_fn, str) and o.observation_fn not in OBSERVATIONS:
        raise EnvError(f"observation_fn: unknown {o.observation_fn!r}; known: "
                       f"{sorted(OBSERVATIONS)} or a callable (tick) -> array")  # fmt: skip
    if o.mode == "sumo-rl":
        for what, value in (("reward_fn", o.reward_fn), ("observation_fn", o.observation_fn)):
            if value in ("drq", "mplight", "wait_norm"):
                raise EnvError(f"{what}: {value!r} needs RESCO's measures, which sumo-rl "
                               "conventions do not measure; use conventions='project'")  # fmt: skip
    for key in ("delta_time", "yellow_time"):
        v = getattr(o, key)
        if v is not None and (int(v) != v or v < 0):
            raise EnvError(f"{key}: expected a whole number of seconds >= 0, got {v!r}")
    if o.delta_time is not None and o.delta_time < 1:
        raise EnvError(f"delta_time: expected >= 1, got {o.delta_time}")
    if o.min_green < 0:
        raise EnvError(f"min_green: expected >= 0, got {o.min_green}")
    if o.num_seconds is not None and not o.num_seconds > 0:
        raise EnvError(f"num_seconds: expected > 0, got {o.num_seconds}")
    if o.sumo_seed != "random" and not (isinstance(o.sumo_seed, int) and 0 <= o.sumo_seed
                                         <= MAX_SEED):  # fmt: skip
        raise EnvError(f"sumo_seed: expected an int in [0, {MAX_SEED}] or 'random', got "
                       f"{o.sumo_seed!r}")  # fmt: skip
    if not o.detection_m > 0:
        raise EnvError(f"detection_m: expected > 0, got {o.detection_m}")


def scenario_of(o: EnvOptions) -> Scenario:
    """The scenario the options select, with their timing (begin, seconds, Δ, Y) applied."""
    if o.name is not None:
        try:
            sc = load_scenario(o.name, o.disturbances)
        except Exception as err:  # ConfigError: an unknown map names the known ones
            raise EnvError(f"scenario {o.name!r}: {err}") from None
    else:
        try:
            sc = user_network(o.net_file, o.route_file, name="user").with_disturbances(
                o.disturbances
            )
        except Exception as err:
            raise EnvError(f"net_file/route_file: {err}") from None
    if o.mode == "sumo-rl" and o.name is None:  # sumo-rl's defaults for a user's files
        begin = 0.0 if o.begin_time is None else float(o.begin_time)
        seconds = 20000.0 if o.num_seconds is None else float(o.num_seconds)
        delta = 5 if o.delta_time is None else int(o.delta_time)
        yellow = 2 if o.yellow_time is None else int(o.yellow_time)
    elif o.mode == "sumo-rl":  # a named map run with sumo-rl's stepping: its time span
        begin = sc.simulation.begin if o.begin_time is None else float(o.begin_time)
        seconds = (sc.simulation.end - begin) if o.num_seconds is None else float(o.num_seconds)
        delta = 5 if o.delta_time is None else int(o.delta_time)
        yellow = 2 if o.yellow_time is None else int(o.yellow_time)
    else:
        begin = sc.simulation.begin if o.begin_time is None else float(o.begin_time)
        seconds = (sc.simulation.end - begin) if o.num_seconds is None else float(o.num_seconds)
        delta = sc.simulation.decision_interval if o.delta_time is None else int(o.delta_time)
        yellow = sc.signals.yellow_s if (o.yellow_time is None and sc.signals) else (
            o.yellow_time or 0)  # fmt: skip
    if sc.signals is None:  # the junction: its own light driving (sumo_bridge.env.junction)
        if o.mode == "sumo-rl":
            raise EnvError("the paper junction has no sumo-rl conventions (its light has two "
                           "actions over SUMO phases); use conventions='project'")  # fmt: skip
        if o.yellow_time is not None or o.begin_time is not None:
            raise EnvError("yellow_time and begin_time are network options; the junction runs "
                           "its scenario's program from 0 s")  # fmt: skip
        sim = _replace(sc.simulation, end=begin + seconds, decision_interval=delta)
        return sc.replace(simulation=sim)
    if delta <= yellow:
        raise EnvError(f"delta_time ({delta} s) must be longer than yellow_time ({yellow} s)")
    sim = _replace(sc.simulation, begin=begin, end=begin + seconds, decision_interval=delta,
                   time_to_teleport=float(o.time_to_teleport))  # fmt: skip
    return sc.replace(simulation=sim, signals=_replace(sc.signals, yellow_s=yellow))


def _replace(struct: Any, **changes: Any) -> Any:
    import msgspec

    return msgspec.structs.replace(struct, **changes)


def net_file_of(sc: Scenario) -> str:
    assert isinstance(sc.network, NetworkFiles)
    return sc.network.net_file


@functools.lru_cache(maxsize=16)
def lane_facts(net_file: str) -> dict[str, tuple[float, float]]:
    """lane id -> (length m, speed limit m/s), read from the net file."""
    out: dict[str, tuple[float, float]] = {}
    for _, el in ET.iterparse(net_file):
        if el.tag == "lane":
            out[el.get("id", "")] = (float(el.get("length", 0)), float(el.get("speed", 0)))
        elif el.tag in ("edge", "junction"):
            el.clear()
    return out
