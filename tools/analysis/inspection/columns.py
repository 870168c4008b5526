"""The per-period columns of `abs-sim inspect`: which DBC signal each one is, its unit, and
the ECU's modes and fault bits by name (the constants of ecu/firmware/mode.py)."""
from __future__ import annotations

from dbc.wheels import HALF, column_names, message_names, signal_names
from ecu.firmware.mode import (ACTIVE, FAILSAFE, STANDBY, VALID_BRAKE_DEMAND, VALID_REFERENCE,
                               VALID_VEHICLE_SPEED, VALID_WHEEL_SPEED)

#: The mode of a period whose ECU_DIAG has timed out (no frame within the DBC timeout): unknown.
NO_MODE = -1
MODE_NAMES = {STANDBY: "STANDBY", ACTIVE: "ACTIVE", FAILSAFE: "FAILSAFE", NO_MODE: "NONE"}
#: ECU_DIAG.FaultReason bits: the inputs the ECU found invalid.
FAULT_BITS = ((VALID_WHEEL_SPEED, "wheel speed"), (VALID_VEHICLE_SPEED, "acceleration"),
              (VALID_REFERENCE, "reference"), (VALID_BRAKE_DEMAND, "brake demand"))

#: The wheels of the logged car (dbc/wheels.py): one column per wheel of each per-wheel signal.
WHEELS = HALF


def _each(name: str, unit: str, message: str, signal: str) -> tuple:
    """The columns of one per-wheel quantity, in wheel order: `name`_f, ... (column_names);
    a message base ending in `_` is one message per wheel (ECU_CTRL_FRONT), else `signal`
    is the base of one signal per wheel (WheelSpeedFront)."""
    n = len(WHEELS)
    per_message = message.endswith("_")
    messages = message_names(message, WHEELS) if per_message else (message,) * n
    signals = (signal,) * n if per_message else signal_names(signal, WHEELS)
    return tuple(zip(column_names(name, WHEELS), (unit,) * n, messages, signals))


#: Per-period columns: (name, unit, message, signal); the message's latest value in the period.
#: v and the wheel speeds are the plant's truth (PLANT_TRUTH_C: no frame the ECU receives
#: carries the vehicle speed); what the sensors read is in omega_meas_*.
PLANT_COLUMNS = (
    ("v", "m/s", "PLANT_TRUTH_C", "VehicleSpeed"),
    *_each("omega", "rad/s", "PLANT_TRUTH_C", "WheelSpeed"),
    *_each("ref", "-", "REFERENCE_SLIP", "RefSlip"),
    ("brake_demand", "-", "BRAKE_DEMAND", "BrakeDemand"),
    *_each("pressure", "bar", "PLANT_TRUTH_A", "Pressure"),
    *_each("true_slip", "-", "PLANT_TRUTH_A", "Slip"),
    ("distance", "m", "PLANT_TRUTH_B", "Distance"),
    ("sim_time", "s", "PLANT_TRUTH_B", "SimTime"),
    ("surface", "-", "PLANT_TRUTH_B", "Surface"),
)
ECU_COLUMNS = (
    ("mode", "-", "ECU_DIAG", "Mode"),
    ("fault_reason", "-", "ECU_DIAG", "FaultReason"),
    *_each("ecu_slip", "-", "ECU_DIAG", "Slip"),
    # build and dump side by side per wheel
    *(c for pair in zip(_each("duty_build", "-", "VALVE_CMD", "DutyBuild"),
                        _each("duty_dump", "-", "VALVE_CMD", "DutyDump")) for c in pair),
    *_each("u", "bar/s", "ECU_CTRL_", "U"),
    *_each("theta_norm", "bar/s", "ECU_CTRL_", "ThetaNorm"),
    *_each("p_hat", "bar", "ECU_CTRL_", "PressureEstimate"),
    *_each("observer_error", "-", "ECU_CTRL_", "ObserverError"),
    ("v_est", "m/s", "ECU_REFSPEED", "VehicleSpeedEstimate"),
    ("accel_est", "m/s^2", "ECU_REFSPEED", "AccelEstimate"),
    ("sensor_fault", "-", "ECU_DIAG", "SensorFault"),
)


def wheel_columns(name: str) -> tuple[str, ...]:
    """The per-wheel column names of one quantity, in wheel order (omega_f, omega_r)."""
    return column_names(name, WHEELS)


#: Columns of messages slower than the period: empty (NaN) in periods without their frame,
#: held from the last frame in the Trace for the plots.
HELD = (*wheel_columns("pressure"), *wheel_columns("true_slip"), "distance", "sim_time",
        "surface", *wheel_columns("u"), *wheel_columns("theta_norm"), *wheel_columns("p_hat"),
        *wheel_columns("observer_error"))
CSV_COLUMNS = (("k", "-"), ("t", "s"), ("v", "m/s"), ("x", "m"),
               *((c, "rad/s") for c in wheel_columns("omega")),
               *((c, "-") for c in wheel_columns("slip"))) + tuple(
    (c[0], c[1]) for c in PLANT_COLUMNS[1 + len(WHEELS):] + ECU_COLUMNS)

def fault_names(reason: int) -> list[str]:
    """The inputs named by the bits of ECU_DIAG.FaultReason."""
    return [name for bit, name in FAULT_BITS if reason & bit]
