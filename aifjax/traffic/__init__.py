"""The paper's traffic-signal instance of the aifjax core (SPEC sections 3, 5, 6)."""
