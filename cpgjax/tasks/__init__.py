"""Tasks learned by the CPG: a gait for the ALLBOT (the walking CPG)."""
