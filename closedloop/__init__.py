"""The closed loop around the simulator: protocol -> scenario -> pool -> sensor -> controller ->
records -> report. Library code for the entry points in `benchmarks/`."""
