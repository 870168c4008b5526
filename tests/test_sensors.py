"""The plant's sensors (plant/sensors.py): edge timing of the toothed wheels, the accelerometer,
their faults and the scenario keys that set them (issue 12 item 1)."""
from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import pytest

from plant.params import GRAVITY
from plant.scenario import ScenarioError, load_scenario, parse_scenario
from plant.sensors import DEFAULT_SENSORS, Sensors
from tools.harness.faults import parse_fault

R = 0.3
T = 0.005


def _drive(sensors: Sensors, omega, v, periods: int, decel: float = 0.0):
    """Advance `sensors` with both wheels at omega(t) (rad/s) and the car at v - decel t."""
    out = []
    t = 0.0
    for k in range(periods):
        w0, w1 = omega(t), omega(t + T)
        v0, v1 = v - decel * t, v - decel * (t + T)
        sensors.advance(t, (w0, w0), (w1, w1), v0, v1)
        out.append((sensors.omega, sensors.long_accel))
        t += T
    return out


def test_constant_speed_reads_the_speed_to_the_edge_jitter():
    s = Sensors(DEFAULT_SENSORS, R, (100.0, 100.0), 0.0, T)
    readings = [o[0][0] for o in _drive(s, lambda t: 100.0, 30.0, 200)]
    # 48 teeth, 2 edges each, at 100 rad/s: ~7.6 edges a period, 2 us jitter over ~3.9 ms: well under 1 %
    assert max(abs(w - 100.0) for w in readings) < 0.5
    assert len(set(readings)) > 10, "the jitter makes each reading differ"


def test_resolution_and_update_rate_fall_at_low_speed():
    """At 5 rad/s one tooth (2 pi / 48 rad) takes 26 ms: 5 periods; the reading changes only
    when an edge comes and lags the decelerating wheel."""
    p = replace(DEFAULT_SENSORS, edge_jitter=0.0, edges_per_tooth=1)
    s = Sensors(p, R, (5.0, 5.0), 0.0, T)
    readings = [o[0][0] for o in _drive(s, lambda t: 5.0 - 2.0 * t, 1.5, 100)]
    changes = sum(1 for a, b in zip(readings, readings[1:]) if a != b)
    assert changes < 0.6 * len(readings)  # many periods without a new edge
    # the truth at the end is 4.0 rad/s; the reading lags behind (it is an edge average)
    assert readings[-1] > 4.0


def test_below_the_dropout_speed_the_sensor_reads_zero():
    s = Sensors(DEFAULT_SENSORS, R, (3.0, 3.0), 0.0, T)
    # 3 rad/s at R = 0.3 m is 0.9 m/s; the wheel slows to 0.3 m/s, below the 0.5 m/s dropout
    out = _drive(s, lambda t: max(1.0, 3.0 - 4.0 * t), 1.0, 200)
    assert out[-1][0] == (0.0, 0.0)


def test_the_noise_is_seeded():
    def readings(seed):
        s = Sensors(replace(DEFAULT_SENSORS, seed=seed), R, (80.0, 70.0), 0.0, T)
        return _drive(s, lambda t: 80.0 - 30.0 * t, 24.0, 50, decel=8.0)

    assert readings(1) == readings(1)
    assert readings(1) != readings(2)


def test_accelerometer_sees_deceleration_pitch_bias_and_grade():
    quiet = replace(DEFAULT_SENSORS, accel_noise=0.0, accel_bias=0.0)
    s = Sensors(quiet, R, (90.0, 90.0), 0.0, T)
    a = _drive(s, lambda t: 90.0 - 20.0 * t, 27.0, 400, decel=8.0)[-1][1]
    k = quiet.pitch_gradient * 8.0  # settled pitch, rad nose down
    assert a == pytest.approx(-8.0 * math.cos(k) - GRAVITY * math.sin(k), rel=1e-6)
    assert a < -8.0  # the nose-down pitch adds gravity's share to the reading
    biased = Sensors(replace(quiet, accel_bias=0.1), R, (90.0, 90.0), 0.05, T)
    a = _drive(biased, lambda t: 90.0, 27.0, 10)[-1][1]  # constant speed up a 5 % grade
    assert a == pytest.approx(GRAVITY * math.sin(math.atan(0.05)) + 0.1, rel=1e-6)


def test_sensor_faults():
    faults = tuple(parse_fault(s) for s in ("wheel-dead:front:0.1", "accel-stuck:0.2", "wheel-noise:rear:5"))
    s = Sensors(DEFAULT_SENSORS, R, (90.0, 90.0), 0.0, T, faults)
    out = _drive(s, lambda t: 90.0 - 20.0 * t, 27.0, 200, decel=6.0)
    assert out[-1][0][0] == 0.0  # dead: no edges, 0 after the dropout time
    assert len({o[1] for o in out[50:]}) == 1  # stuck from 0.2 s
    rear = [o[0][1] for o in out]
    assert max(abs(b - a) for a, b in zip(rear, rear[1:])) > 5.0  # noisy
    low = Sensors(DEFAULT_SENSORS, R, (20.0, 20.0), 0.0, T, (parse_fault("wheel-dropout:rear:5"),))
    out = _drive(low, lambda t: 20.0 - 10.0 * t, 6.0, 100, decel=3.0)  # 6 m/s -> 4.5 m/s
    assert out[-1][0][1] == 0.0 and out[-1][0][0] > 0.0


def test_scenario_keys_set_the_sensors_and_grade():
    s = parse_scenario({"name": "x", "v0": 20, "grade_percent": -3,
                        "sensors": {"teeth": 60, "accel_bias_mps2": 0.1, "pitch_deg_per_g": 2,
                                    "edge_jitter_us": 5, "seed": 7},
                        "segment": [{"surface": "dry"}]}, "t")
    p = s.sensor_params()
    assert (p.teeth, p.accel_bias, p.seed) == (60, 0.1, 7)
    assert p.edge_jitter == pytest.approx(5e-6)
    assert p.pitch_gradient == pytest.approx(math.radians(2) / GRAVITY)
    assert s.vehicle_params().grade == pytest.approx(-0.03)
    assert load_scenario("paper").sensor_params() == DEFAULT_SENSORS
    assert load_scenario("paper").vehicle_params().grade == 0.0


@pytest.mark.parametrize("extra, key", [
    ({"sensors": {"teeth": 3}}, "sensors.teeth"),
    ({"sensors": {"teeth": 48.5}}, "sensors.teeth"),
    ({"sensors": {"gain": 1}}, "sensors.gain"),
    ({"sensors": 5}, "sensors"),
    ({"grade_percent": 40}, "grade_percent"),
])
def test_bad_sensor_keys_name_the_key(extra, key):
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        parse_scenario({"name": "x", "v0": 20, "segment": [{"surface": "dry"}], **extra}, "t")


def test_a_bad_sensor_key_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nv0 = 20.0\n[sensors]\nteeth = 2\n[[segment]]\nsurface = "dry"\n')
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "simulate", "--scenario", str(bad)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "sensors.teeth" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
