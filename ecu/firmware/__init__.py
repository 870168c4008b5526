"""The fixed-point firmware ODAFNC: integer arithmetic only in the cyclic step.

calibration_q.py derives every integer constant at init (it may use floats);
the step modules (listed in STEP_MODULES) contain no float at all, which
tests/test_no_float.py checks on their syntax tree. qformat.py defines the
Q formats once; output.py is the raw record (EcuOutput) a step returns.
"""
STEP_MODULES = (
    "satmath", "slip", "observer", "fuzzy_basis", "adaptation", "robust",
    "control_law", "pressure_estimate", "valve_map", "mode", "controller", "qformat",
    "output", "peak_slip", "refspeed", "operands",
)
