"""The closed loop around the simulator: protocol -> scenario -> pool -> sensor -> controller ->
records -> report. Library code for the entry points in `benchmarks/`."""

from sumo_bridge.extra import require_extra

require_extra("closedloop", ("pandas", "pyarrow", "matplotlib", "tqdm"))
