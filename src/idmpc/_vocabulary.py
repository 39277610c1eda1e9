"""Closed vocabularies shared by the library and the scenario files (importing this is free)."""

#: Objectives of the input design SDP (see :func:`idmpc.design.design_input`).
OBJECTIVES = ("input_power", "output_power", "reference_power", "weighted", "A", "E", "D")
