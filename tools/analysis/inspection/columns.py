"""The per-period columns of `abs-sim inspect`: which DBC signal each one is, its unit, and
the ECU's modes and fault bits by name (the constants of ecu/firmware/mode.py)."""
from __future__ import annotations

from ecu.firmware.mode import (ACTIVE, FAILSAFE, STANDBY, VALID_BRAKE_DEMAND, VALID_REFERENCE,
                               VALID_VEHICLE_SPEED, VALID_WHEEL_SPEED)

#: The mode of a period whose ECU_DIAG has timed out (no frame within the DBC timeout): unknown.
NO_MODE = -1
MODE_NAMES = {STANDBY: "STANDBY", ACTIVE: "ACTIVE", FAILSAFE: "FAILSAFE", NO_MODE: "NONE"}
#: ECU_DIAG.FaultReason bits: the inputs the ECU found invalid.
FAULT_BITS = ((VALID_WHEEL_SPEED, "wheel speed"), (VALID_VEHICLE_SPEED, "acceleration"),
              (VALID_REFERENCE, "reference"), (VALID_BRAKE_DEMAND, "brake demand"))

#: Per-period columns: (name, unit, message, signal); the message's latest value in the period.
#: v and the wheel speeds are the plant's truth (PLANT_TRUTH_C, issue 12: no frame the ECU
#: receives carries the vehicle speed); what the sensors read is in omega_meas_*.
PLANT_COLUMNS = (
    ("v", "m/s", "PLANT_TRUTH_C", "VehicleSpeed"),
    ("omega_f", "rad/s", "PLANT_TRUTH_C", "WheelSpeedFront"),
    ("omega_r", "rad/s", "PLANT_TRUTH_C", "WheelSpeedRear"),
    ("ref_f", "-", "REFERENCE_SLIP", "RefSlipFront"),
    ("ref_r", "-", "REFERENCE_SLIP", "RefSlipRear"),
    ("brake_demand", "-", "BRAKE_DEMAND", "BrakeDemand"),
    ("pressure_f", "bar", "PLANT_TRUTH_A", "PressureFront"),
    ("pressure_r", "bar", "PLANT_TRUTH_A", "PressureRear"),
    ("true_slip_f", "-", "PLANT_TRUTH_A", "SlipFront"),
    ("true_slip_r", "-", "PLANT_TRUTH_A", "SlipRear"),
    ("distance", "m", "PLANT_TRUTH_B", "Distance"),
    ("sim_time", "s", "PLANT_TRUTH_B", "SimTime"),
    ("surface", "-", "PLANT_TRUTH_B", "Surface"),
)
ECU_COLUMNS = (
    ("mode", "-", "ECU_DIAG", "Mode"),
    ("fault_reason", "-", "ECU_DIAG", "FaultReason"),
    ("ecu_slip_f", "-", "ECU_DIAG", "SlipFront"),
    ("ecu_slip_r", "-", "ECU_DIAG", "SlipRear"),
    ("duty_build_f", "-", "VALVE_CMD", "DutyBuildFront"),
    ("duty_dump_f", "-", "VALVE_CMD", "DutyDumpFront"),
    ("duty_build_r", "-", "VALVE_CMD", "DutyBuildRear"),
    ("duty_dump_r", "-", "VALVE_CMD", "DutyDumpRear"),
    ("u_f", "bar/s", "ECU_CTRL_FRONT", "U"),
    ("u_r", "bar/s", "ECU_CTRL_REAR", "U"),
    ("theta_norm_f", "bar/s", "ECU_CTRL_FRONT", "ThetaNorm"),
    ("theta_norm_r", "bar/s", "ECU_CTRL_REAR", "ThetaNorm"),
    ("p_hat_f", "bar", "ECU_CTRL_FRONT", "PressureEstimate"),
    ("p_hat_r", "bar", "ECU_CTRL_REAR", "PressureEstimate"),
    ("observer_error_f", "-", "ECU_CTRL_FRONT", "ObserverError"),
    ("observer_error_r", "-", "ECU_CTRL_REAR", "ObserverError"),
    ("v_est", "m/s", "ECU_REFSPEED", "VehicleSpeedEstimate"),
    ("accel_est", "m/s^2", "ECU_REFSPEED", "AccelEstimate"),
    ("sensor_fault", "-", "ECU_DIAG", "SensorFault"),
)
#: Columns of messages slower than the period: empty (NaN) in periods without their frame,
#: held from the last frame in the Trace for the plots.
HELD = ("pressure_f", "pressure_r", "true_slip_f", "true_slip_r", "distance", "sim_time",
        "surface", "u_f", "u_r", "theta_norm_f", "theta_norm_r", "p_hat_f", "p_hat_r",
        "observer_error_f", "observer_error_r")
CSV_COLUMNS = (("k", "-"), ("t", "s"), ("v", "m/s"), ("x", "m"), ("omega_f", "rad/s"),
               ("omega_r", "rad/s"), ("slip_f", "-"), ("slip_r", "-")) + tuple(
    (c[0], c[1]) for c in PLANT_COLUMNS[3:] + ECU_COLUMNS)


def fault_names(reason: int) -> list[str]:
    """The inputs named by the bits of ECU_DIAG.FaultReason."""
    return [name for bit, name in FAULT_BITS if reason & bit]
