"""Onboard optimal-slip estimator, float reference: peak seeking on the tyre force (issue 12).

No sensor measures the slip at the friction peak; this block finds it from
what the ECU has, per wheel and cycle k (period T):

1. Tyre force from the wheel dynamics (15), I w' = R F_x - K_b (P - P_low):
       F_k = (K_b max(P_hat_{k-1} - P_low, 0) + I (w_k - w_{k-1}) / T) / R,
   slip s_mid = (s_{k-1} + s_k) / 2. The wheel readings are edge-timed
   (plant/sensors.py): each is the mean speed between the first and last
   tooth edge of the period before the sample, so it stands for the speed
   T/2 before it, and the difference w_k - w_{k-1} for the interval that
   ends one cycle back, centred on the previous sample: there the ECU's own
   pressure estimate is P_hat_{k-1}. (Taking the mean of P_hat_{k-1} and
   P_hat_k instead, half a cycle late, biased the slope on paper's dry to
   0.02 where it is 0.11: the inertia term swings by +-2.5 kN with the
   dither and the tyre force it hides by a few 10 N.) F and s_mid then go
   through running means over BOX cycles: dw/dt over BOX cycles, so that the
   readings' edge-timing noise (0.05 rad/s rms) enters BOX times less.
   mu_veh = a / g from the vehicle deceleration a of the reference-speed
   estimator (ecu/floatref/refspeed.py, its accelerometer-based a_hat).
2. The local slope of F over s, dF/ds, from the dither (step 4): F and s
   are averaged over each half period of the dither (a block: the window of
   DITHER_HALF cycles from LAG cycles after the dither switches, where the
   slip follows it, of which the first SKIP are left out, the slip's
   transition); with three consecutive blocks j-1, j, j+1 the second
   differences N = F_j - (F_{j-1} + F_{j+1}) / 2 and D = s_j - (s_{j-1} +
   s_{j+1}) / 2 cancel every linear drift of F and s (speed, load, the
   estimate's own motion), and the slope is their ratio, least squares with
   forgetting over the blocks (time constant FORGET_S): c1 = sum l^i sigma N /
   sum l^i sigma D, sigma = the dither sign of block j. Normalised, g = c1 s_j / F_j is
   the elasticity d ln F / d ln s: positive left of the peak, negative right
   of it, 0 at the peak (the dmu/dslip sign of a peak-seeking ABS).
   The brake gain K_b and the wheel's inertia I in F are the ECU's
   calibration, and the net N is only 2-5 % of the brake-torque term's
   second difference N_P, which cancels the inertia term's N_I = N - N_P
   (measured on custom-split and ice): a K_b 10 % below the car's reads as
   a climb of about 0.1 |N_P|, an I 10 % above the car's as one of 0.1 N_I.
   So on low grip (mu_veh's slow mean below TOL_MU), where the true slope is
   the smallest, N counts only beyond GAIN_TOL |N_P| + INERTIA_TOL |N_I| (the
   sums with forgetting: N shrunk towards 0 by that).
3. Peak seeking: d ln s_hat / dt = KAPPA sat(g, +-G_MAX) (Euler, once per
   block: s_hat <- s_hat (1 + KAPPA T H g)), s_hat clamped to
   [S_MIN, S_MAX]. It starts at S_START, is seeded at the prior s0(mu) of
   Burckhardt's published curves (docs/ASSUMPTIONS.md) SETTLE cycles after
   the start (the first friction estimate, once the initial application is
   over; EARLY_SETTLE cycles if mu_veh < EARLY_MU then, low grip; a wheel
   whose slope already says climb, from above the prior, keeps its s_hat
   and its sums) and re-seeded there when mu_veh leaves its
   slow mean by more than JUMP_RATIO (a surface change), SETTLE cycles or
   more after the last seed; a re-seed only moves s_hat the way mu moved
   (more grip: up, less: down). After the first seed s_hat never falls
   below the prior of the current mu_veh (a floor: when the grip rises,
   s_hat rises with it at once).
   A block counts only if every sample's slip was within +-GATE s_hat of
   the y_m of the cycle before (the wheel tracking its reference, not the
   transients of the initial application or of a surface change).
4. Excitation: a square dither of +-DITHER of s_hat, half period
   DITHER_HALF cycles, front and rear in anti-phase (the deceleration of
   the car stays smoother), so that var(s) > 0 while the ODAFNC tracks.
5. y_m = the desired slip s_hat (1 +- DITHER) through (43) with beta =
   SMOOTH_RATE / 2: the tail of the tanh solution of (43) is a first-order
   approach at rate 2 beta, which is what y_m does each cycle. Slower than
   the table's (beta = 30 1/s): the slip follows the dither gently, so the
   wheel's acceleration, to whose timing the force of step 1 is the most
   sensitive, stays small.

| quantity | code      | unit  |
|----------|-----------|-------|
| w        | omega     | rad/s |
| v        | v         | m/s   |
| a        | decel     | m/s^2, positive when braking |
| P_hat    | p_hat     | Pa    |
| F_x      | force     | N     |
| s_hat    | s_hat     | -     |
| y_m      | y_m       | -     |

The firmware twin (ecu/firmware/peak_slip.py) computes the same in integers.
"""
from __future__ import annotations

import math

from ecu.calibration.odafnc import SPEED_FLOOR
from ecu.calibration.peak_slip import DEFAULT_PEAK_SLIP, GRAVITY, PeakSlipCalibration

#: the estimator's constants are its calibration table, ecu/calibration/peak_slip.py (the
#: names above in upper case are its fields: DITHER_HALF is `dither_half`)


def prior_slip(mu: float, prior: tuple = DEFAULT_PEAK_SLIP.prior) -> float:
    """The prior optimal slip for a friction level mu: linear between Burckhardt's peaks."""
    (m0, s0), (m1, s1), (m2, s2) = prior
    if mu <= m0:
        return s0
    if mu <= m1:
        return s0 + (s1 - s0) * (mu - m0) / (m1 - m0)
    if mu <= m2:
        return s1 + (s2 - s1) * (mu - m1) / (m2 - m1)
    return s2


class PeakSlip:
    """The estimator for `channels` wheels; `begin` once per cycle, then `step` per channel."""

    def __init__(self, cal, channels: int | None = None,
                 pc: PeakSlipCalibration = DEFAULT_PEAK_SLIP) -> None:
        """`cal`: the ECU's calibration (period, the plant model); `pc`: the estimator's."""
        self.cal = cal
        self.pc = pc
        self.n = channels or cal.channels
        self.lam = math.exp(-cal.period * self.pc.dither_half / self.pc.forget_s)
        self.smooth = 1.0 - math.exp(-self.pc.smooth_rate * cal.period)
        self.mu_alpha = 1.0 - math.exp(-cal.period / self.pc.mu_slow_s)
        self.reset()

    def reset(self) -> None:
        """Blocks empty, s_hat at S_START, y_m at s_hat."""
        n = self.n
        self.s_hat = [self.pc.s_start] * n
        self.y_m = [self.pc.s_start] * n
        self.w_prev = [None] * n
        self.s_prev = [0.0] * n
        self.p_prev = [0.0] * n
        # block sums of s and F, count, all gated in, sum of the torque term
        self.acc = [[0.0, 0.0, 0, True, 0.0] for _ in range(n)]
        # the last three blocks: (mean s, mean F, sign, mean torque term) or None
        self.blocks = [[] for _ in range(n)]
        self.num = [0.0] * n  # sum l^i sigma N
        self.num_p = [0.0] * n  # sum l^i sigma N of the brake-torque term alone
        self.den = [0.0] * n  # sum l^i sigma D
        self.ring = [[] for _ in range(n)]  # the last BOX (force, slip, torque term), oldest first
        self.mu_slow = 0.0
        self.settled = 0
        self.seeded = False
        self.floor = self.pc.s_min
        self.k = 0

    def _clear(self, ch: int) -> None:
        """Channel ch's block sums, blocks and slope sums emptied."""
        self.blocks[ch] = []
        self.acc[ch] = [0.0, 0.0, 0, True, 0.0]
        self.num[ch] = self.den[ch] = self.num_p[ch] = 0.0

    def reseed(self, mu: float, direction: int = 0) -> None:
        """A seed at the prior of mu. The first (direction 0): every channel to the prior,
        its blocks and sums emptied, except a channel whose slope says climb (g > 0) from
        above the prior, which keeps both. A surface change (direction +1: mu rose, -1: it
        fell): every channel's blocks and sums emptied, s_hat moved to the prior only if
        that moves it the same way (more grip: not below s_hat; less: not above)."""
        p = prior_slip(mu, self.pc.prior)
        for ch in range(self.n):
            if direction == 0:
                if not (self.num[ch] > 0.0 and self.den[ch] > 0.0 and self.s_hat[ch] > p):
                    self._clear(ch)
                    self.s_hat[ch] = p
                continue
            self._clear(ch)
            if direction > 0:
                self.s_hat[ch] = max(self.s_hat[ch], p)
            else:
                self.s_hat[ch] = min(self.s_hat[ch], p)

    def begin(self, decel: float, active: bool) -> None:
        """Once per cycle before the channels, on the vehicle deceleration (m/s^2, > 0
        braking; the reference-speed estimator's): mu_veh = a / g, the first seeding at the
        prior SETTLE cycles after the start (EARLY_SETTLE on low grip), and the watch for
        surface changes after it."""
        mu = max(decel, 0.0) / GRAVITY
        if not active:
            self.mu_slow = mu
            return
        if not self.seeded and (self.settled == self.pc.settle or (
                self.settled >= self.pc.early_settle and mu < self.pc.early_mu)):  # the first estimate
            self.reseed(mu)
            self.seeded = True
            self.mu_slow = mu
            self.settled = 0
        elif (self.settled >= self.pc.settle and self.mu_slow > self.pc.mu_floor
                and abs(mu - self.mu_slow) > self.pc.jump_ratio * self.mu_slow):
            self.reseed(mu, 1 if mu > self.mu_slow else -1)
            self.mu_slow = mu
            self.settled = 0
        self.settled += 1
        self.mu_slow += self.mu_alpha * (mu - self.mu_slow)
        self.floor = prior_slip(mu, self.pc.prior) if self.seeded else self.pc.s_min
        self.k += 1

    def sign(self, ch: int, k: int) -> float:
        """The dither sign of channel ch at cycle k (rear in anti-phase)."""
        sign = 1.0 if (k // self.pc.dither_half) % 2 == 0 else -1.0
        return -sign if ch % 2 else sign

    def _close_block(self, ch: int) -> None:
        """End of a block: its means into the last three, and the slope sums from them."""
        acc = self.acc[ch]
        blocks = self.blocks[ch]
        good = acc[3] and acc[2] == self.pc.dither_half - self.pc.skip
        blocks.append((acc[0] / acc[2], acc[1] / acc[2], self.sign(ch, self.k - self.pc.lag - 1),
                       acc[4] / acc[2]) if good else None)
        if len(blocks) > 3:
            blocks.pop(0)
        self.acc[ch] = [0.0, 0.0, 0, True, 0.0]
        if len(blocks) < 3 or None in blocks:
            return
        (s0, f0, _, p0), (s1, f1, sg, p1), (s2, f2, _, p2) = blocks
        self.num[ch] = self.lam * self.num[ch] + sg * (f1 - 0.5 * (f0 + f2))
        self.num_p[ch] = self.lam * self.num_p[ch] + sg * (p1 - 0.5 * (p0 + p2))
        self.den[ch] = self.lam * self.den[ch] + sg * (s1 - 0.5 * (s0 + s2))
        if self.den[ch] > self.pc.d_floor * s1 and f1 > 0.0:
            # K_b and I are known to GAIN_TOL and INERTIA_TOL: the brake-torque and inertia terms'
            # parts of N are that uncertain, and on low grip they cancel to a twentieth: only N
            # beyond that counts
            num = self.num[ch]
            pc = self.pc
            tol = (pc.gain_tol * abs(self.num_p[ch]) + pc.inertia_tol * abs(num - self.num_p[ch])
                   if self.mu_slow < pc.tol_mu else 0.0)
            num = num - tol if num > tol else num + tol if num < -tol else 0.0
            g = num / self.den[ch] * s1 / f1
            g = max(-self.pc.g_max, min(self.pc.g_max, g))
            self.s_hat[ch] *= 1.0 + self.pc.kappa * self.cal.period * self.pc.dither_half * g
            self.s_hat[ch] = max(self.pc.s_min, min(self.pc.s_max, self.s_hat[ch]))

    def step(self, ch: int, omega: float, v: float, p_hat: float, active: bool) -> float:
        """One cycle of channel ch: update from (omega, v, P_hat); returns y_m."""
        cal = self.cal
        s = 1.0 - cal.wheel_radius * omega / max(v, SPEED_FLOOR)
        if self.w_prev[ch] is not None and active:
            # the wheel readings are edge averages, T/2 late: their difference stands for the
            # interval that ends one cycle back, where P_hat is the previous cycle's
            torque = cal.brake_gain * max(self.p_prev[ch] - cal.reservoir_pressure, 0.0)
            force = (torque + cal.wheel_inertia * (omega - self.w_prev[ch]) / cal.period) / cal.wheel_radius
            s_mid = 0.5 * (s + self.s_prev[ch])
            ring = self.ring[ch]
            ring.append((force, s_mid, torque / cal.wheel_radius))
            if len(ring) > self.pc.box:
                ring.pop(0)
            acc = self.acc[ch]
            # the part of the window that counts
            if (self.k - self.pc.lag - 1) % self.pc.dither_half >= self.pc.skip:
                acc[0] += sum(x[1] for x in ring) / self.pc.box  # running means over BOX cycles
                acc[1] += sum(x[0] for x in ring) / self.pc.box
                acc[4] += sum(x[2] for x in ring) / self.pc.box
                acc[2] += 1
                if len(ring) < self.pc.box:
                    acc[3] = False
            if abs(s_mid - self.y_m[ch]) > self.pc.gate * self.s_hat[ch]:  # not tracking y_m
                acc[3] = False
            if (self.k - self.pc.lag) % self.pc.dither_half == 0:
                self._close_block(ch)
            if self.s_hat[ch] < self.floor:  # not below the prior of the friction now
                self.s_hat[ch] = self.floor
        else:
            self.ring[ch] = []
        self.w_prev[ch] = omega
        self.s_prev[ch] = s
        self.p_prev[ch] = p_hat
        target = (self.s_hat[ch] * (1.0 + self.sign(ch, self.k) * self.pc.dither) if active
                  else self.s_hat[ch])
        self.y_m[ch] += self.smooth * (target - self.y_m[ch])
        return self.y_m[ch]
