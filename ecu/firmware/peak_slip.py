"""Onboard optimal-slip estimator, firmware: the float twin's peak seeking in integers (issue 12).

The algorithm is ecu/floatref/peak_slip.py's, step for step (force from the
wheel dynamics (15) with P_hat one cycle back, where the edge-timed wheel
reading's difference stands; running means over BOX cycles; block means over
the settled part of each dither half period; the second differences that
cancel linear drifts; the slope by least squares with forgetting; on low
grip N shrunk by the brake gain's and the inertia's tolerances on the torque
and inertia terms' own sums; the
elasticity g; peak seeking on ln s_hat; the first seed (kept where the slope
says climb) and the re-seeds on a surface change at Burckhardt's prior of
mu_veh = a / g; the floor s_hat >= that prior; the gate on the tracking
error; the dither; y_m through (43)). The vehicle speed of `step` and the
deceleration of `begin` are the reference-speed estimator's (refspeed.py:
v_ref_raw, decel_raw), as ecu/firmware/controller.py passes them.
Constants come from ecu/firmware/calibration_q.py `derive_peak` (PeakCalibration).

| quantity          | code          | unit         | format                          |
|-------------------|---------------|--------------|---------------------------------|
| w                 | wheel_raw     | rad/s        | raw 0.01                        |
| v                 | speed_raw     | m/s          | raw 0.01                        |
| P_hat             | p_hat_q8      | bar          | Q8                              |
| a (deceleration)  | decel_raw     | m/s^2        | raw 0.001, positive when braking |
| mu_veh = a / g    | mu_q15        | -            | Q15                             |
| s, s_hat, y_m     | *_q15         | -            | Q15                             |
| F_x               | force_q2      | N            | Q2 (0.25 N)                     |
| running sums      | sum_f, sum_s  | N, -         | sum of BOX Q2 / Q15 values      |
| block sums        | acc_s, acc_f  | -, N         | sum of H - SKIP Q15 / Q2 running means |
| N, D sums         | num, den      | N, -         | 2 x block sums (Q2, Q15), forgetting Q15 |
| N_P: K_b P alone  | num_p         | N            | as num (the brake-torque term, Q2) |
| N_I: I dw/dt      | num - num_p   | N            | as num (the inertia term)       |
| g (elasticity)    | g_q15         | -            | Q15, clamped to +-g_max_q15     |

Scaling and overflow (H = DITHER_HALF = 20, SKIP = 4, BOX = 4 at the default):
* mu_q15 = decel_raw x inv_g_milli_q31 >> 16 (0.001 / g x 2^31 = 218979;
  decel_raw < 2^15: < 2^33).
* force_q2 = ((K_b (P_hat_{k-1} - P_low) + I dw/dt) / R) in Q2: the torque is
  (dp_q8 * kb_q8) >> 8 in Q8 N m (dp < 2^16 bar in Q8 is < 2^24, kb_q8 =
  15 N m/bar x 2^8 < 2^13: product < 2^37); the inertia term dw_raw *
  inertia_q8 (I x 0.01 / T x 2^8 = 1536 at 3 kg m^2, 5 ms; |dw_raw| < 2^16:
  < 2^27); the sum times inv_r_q16 (2^16 / R) >> 22 gives Q2 N (< 2^18 for
  any force below 65 kN).
* running means: BOX values of < 2^18 (force) and < 2^15 (slip), summed
  (< 2^20, < 2^17) and shifted back by BOX_SHIFT with rounding.
* block sums: H - SKIP values of < 2^15 (slip) and < 2^18 (force): < 2^20,
  < 2^23; N = 2 F_j - F_{j-1} - F_{j+1} < 2^25, D < 2^22, and with forgetting
  l < 1 (sum of l^i < 1 / (1 - l) = 3.5 at the default) the sums stay below
  2^27 and 2^24; saturated there.
* the gain tolerance: num_p as num (< 2^27, saturated), num - num_p < 2^28;
  tol = (|num_p| gain_tol_q15 + |num - num_p| inertia_tol_q15) >> 15 < 2^28
  (products < 2^43); num shrunk by tol towards 0 stays within +-2^27.
* g_q15 = (num * s_j << 15) // (den * f_j): num * s_j < 2^47, shifted < 2^62
  (int64); den * f_j < 2^47. Floor division of integers only.
* s_hat += (s_hat * g_q15 * step_q15) >> 30, |g| <= 0.5, step = KAPPA T H:
  < 2^15 x 2^14 x 2^15 = 2^44.
"""
from __future__ import annotations

from ecu.firmware.qformat import Q15, Q15_SHIFT
from ecu.firmware.satmath import sat
from ecu.firmware.slip import slip_q15

NUM_LIMIT = (1 << 27) - 1  # saturation of the N sum (see the scaling note)
DEN_LIMIT = (1 << 24) - 1  # and of the D sum


def prior_q15(mu_q15: int, pc) -> int:
    """The prior optimal slip for mu: linear between Burckhardt's (mu, slip) peaks, Q15."""
    mus, ss = pc.prior_mu_q15, pc.prior_s_q15
    if mu_q15 <= mus[0]:
        return ss[0]
    for i in range(1, len(mus)):
        if mu_q15 <= mus[i]:
            return ss[i - 1] + ((ss[i] - ss[i - 1]) * (mu_q15 - mus[i - 1])) // (mus[i] - mus[i - 1])
    return ss[-1]


class PeakSlip:
    """The estimator for pc.channels wheels: `begin` once per cycle, then `step` per channel."""

    def __init__(self, pc) -> None:
        """Every state list, once (the step only rewrites their elements)."""
        self.pc = pc
        n = pc.channels
        self.s_hat_q15 = [0] * n
        self.y_m_q15 = [0] * n
        self.w_prev = [0] * n
        self.s_prev = [0] * n
        self.p_prev = [0] * n
        self.seen = [False] * n
        self.acc_s = [0] * n
        self.acc_f = [0] * n
        self.acc_p = [0] * n  # block sum of the brake-torque term alone
        self.acc_n = [0] * n
        self.acc_ok = [True] * n
        self.blk_s = [[0, 0, 0] for _ in range(n)]  # the last three blocks, oldest first
        self.blk_f = [[0, 0, 0] for _ in range(n)]
        self.blk_p = [[0, 0, 0] for _ in range(n)]
        self.blk_ok = [[False, False, False] for _ in range(n)]
        self.num = [0] * n
        self.den = [0] * n
        self.num_p = [0] * n  # the N sum of the torque term
        self.ring_f = [[0] * pc.box for _ in range(n)]  # the last BOX forces and slips
        self.ring_s = [[0] * pc.box for _ in range(n)]
        self.ring_p = [[0] * pc.box for _ in range(n)]
        self.sum_f = [0] * n
        self.sum_s = [0] * n
        self.sum_p = [0] * n
        self.fill = [0] * n  # samples in the ring since the estimator (re)started
        self.reset()

    def reset(self) -> None:
        """Blocks empty, s_hat and y_m at the start value."""
        pc = self.pc
        for ch in range(pc.channels):
            self.s_hat_q15[ch] = pc.s_start_q15
            self.y_m_q15[ch] = pc.s_start_q15
            self.seen[ch] = False
            self.fill[ch] = 0
            self._clear(ch)
        self.mu_slow_q15 = 0
        self.settled = 0
        self.seeded = False
        self.floor_q15 = pc.s_min_q15
        self.k = 0

    def _clear(self, ch: int) -> None:
        """Channel ch's block sums, blocks and slope sums emptied."""
        self.acc_s[ch] = 0
        self.acc_f[ch] = 0
        self.acc_p[ch] = 0
        self.acc_n[ch] = 0
        self.acc_ok[ch] = True
        for j in range(3):
            self.blk_ok[ch][j] = False
        self.num[ch] = 0
        self.den[ch] = 0
        self.num_p[ch] = 0

    def begin(self, decel_raw: int, active: bool) -> None:
        """Once per cycle before the channels, on the reference-speed estimator's deceleration
        (raw 0.001 m/s^2, > 0 braking): mu_veh = a / g, the first seeding at the prior
        `settle` cycles after the start (`early` below early_mu), and the watch for surface
        changes after it."""
        pc = self.pc
        mu = ((decel_raw if decel_raw > 0 else 0) * pc.inv_g_milli_q31) >> 16  # -> Q15 of g
        if not active:
            self.mu_slow_q15 = mu
            return
        diff = mu - self.mu_slow_q15
        if diff < 0:
            diff = -diff
        # the first friction estimate: `settle` cycles after the start, `early` on low grip
        first = not self.seeded and (self.settled == pc.settle or (
            self.settled >= pc.early and mu < pc.early_mu_q15))
        if first or (self.settled >= pc.settle and self.mu_slow_q15 > pc.mu_floor_q15
                     and (diff << Q15_SHIFT) > pc.jump_q15 * self.mu_slow_q15):
            s0 = prior_q15(mu, pc)
            for ch in range(pc.channels):
                sh = self.s_hat_q15[ch]
                if first:  # to the prior, unless this wheel's slope says climb from above it
                    if not (self.num[ch] > 0 and self.den[ch] > 0 and sh > s0):
                        self._clear(ch)
                        self.s_hat_q15[ch] = s0
                    continue
                self._clear(ch)  # a surface change: s_hat moves only the way mu moved
                if (mu > self.mu_slow_q15 and s0 > sh) or (mu < self.mu_slow_q15 and s0 < sh):
                    self.s_hat_q15[ch] = s0
            self.mu_slow_q15 = mu
            self.settled = 0
            self.seeded = True
        self.settled += 1
        self.mu_slow_q15 += ((mu - self.mu_slow_q15) * pc.mu_alpha_q15 + (1 << 14)) >> Q15_SHIFT
        self.floor_q15 = prior_q15(mu, pc) if self.seeded else pc.s_min_q15
        self.k += 1

    def sign(self, ch: int, k: int) -> int:
        """The dither sign (+1 / -1) of channel ch at cycle k (odd channels in anti-phase)."""
        s = 1 if (k // self.pc.dither_half) % 2 == 0 else -1
        return -s if ch % 2 else s

    def _close_block(self, ch: int) -> None:
        """End of a block: into the last three; with three good ones, the slope and s_hat."""
        pc = self.pc
        bs, bf, bo, bp = self.blk_s[ch], self.blk_f[ch], self.blk_ok[ch], self.blk_p[ch]
        for j in range(2):
            bs[j] = bs[j + 1]
            bf[j] = bf[j + 1]
            bp[j] = bp[j + 1]
            bo[j] = bo[j + 1]
        bs[2] = self.acc_s[ch]
        bf[2] = self.acc_f[ch]
        bp[2] = self.acc_p[ch]
        bo[2] = self.acc_ok[ch] and self.acc_n[ch] == pc.dither_half - pc.skip
        self.acc_s[ch] = 0
        self.acc_f[ch] = 0
        self.acc_p[ch] = 0
        self.acc_n[ch] = 0
        self.acc_ok[ch] = True
        if not (bo[0] and bo[1] and bo[2]):
            return
        # the middle block's dither sign: the newest block's (cycle k - lag - 1) reversed
        sg = -self.sign(ch, self.k - pc.lag - 1)
        n2 = sg * (2 * bf[1] - bf[0] - bf[2])
        d2 = sg * (2 * bs[1] - bs[0] - bs[2])
        p2 = sg * (2 * bp[1] - bp[0] - bp[2])
        self.num[ch] = sat(((self.num[ch] * pc.lam_q15 + (1 << 14)) >> Q15_SHIFT) + n2,
                           -NUM_LIMIT, NUM_LIMIT)
        self.den[ch] = sat(((self.den[ch] * pc.lam_q15 + (1 << 14)) >> Q15_SHIFT) + d2,
                           -DEN_LIMIT, DEN_LIMIT)
        self.num_p[ch] = sat(((self.num_p[ch] * pc.lam_q15 + (1 << 14)) >> Q15_SHIFT) + p2,
                             -NUM_LIMIT, NUM_LIMIT)
        s1, f1 = bs[1], bf[1]
        # den > D_FLOOR s_j: in sums, den (2 H Q15) against d_floor_q15 x s1 (H Q15) x 2
        if f1 <= 0 or (self.den[ch] << Q15_SHIFT) <= 2 * pc.d_floor_q15 * s1:
            return
        # K_b and I known to gain_tol, inertia_tol on low grip: only N beyond gain_tol |N_P| +
        # inertia_tol |N_I| (N_P: the torque term's sum, N_I = N - N_P the inertia term's; Q15)
        num = self.num[ch]
        if self.mu_slow_q15 < pc.tol_mu_q15:
            np_abs = self.num_p[ch] if self.num_p[ch] > 0 else -self.num_p[ch]
            ni = num - self.num_p[ch]
            ni_abs = ni if ni > 0 else -ni
            tol = (np_abs * pc.gain_tol_q15 + ni_abs * pc.inertia_tol_q15) >> Q15_SHIFT
            num = num - tol if num > tol else num + tol if num < -tol else 0
        g = ((num * s1) << Q15_SHIFT) // (self.den[ch] * f1)
        g = sat(g, -pc.g_max_q15, pc.g_max_q15)
        s = self.s_hat_q15[ch]
        s += (s * g * pc.step_q15 + (1 << 29)) >> 30
        self.s_hat_q15[ch] = sat(s, pc.s_min_q15, pc.s_max_q15)

    def step(self, ch: int, wheel_raw: int, speed_raw: int, p_hat_q8: int, active: bool) -> int:
        """One cycle of channel ch on raw inputs and the ECU's P_hat; returns y_m in Q15."""
        pc = self.pc
        s = slip_q15(wheel_raw, speed_raw, pc.radius_q16, pc.speed_floor_raw)
        if self.seen[ch] and active:
            # (15) at the instant the wheel reading's difference stands for (the readings are
            # edge averages, T/2 late): P_hat one cycle back, the slip between both readings
            dp = self.p_prev[ch] - pc.reservoir_q8
            torque_q8 = (dp * pc.kb_q8) >> 8 if dp > 0 else 0  # N m, Q8
            brake_q2 = (torque_q8 * pc.inv_r_q16) >> 22  # the torque term alone, Q2 N
            torque_q8 += (wheel_raw - self.w_prev[ch]) * pc.inertia_q8  # + I dw/dt
            force_q2 = (torque_q8 * pc.inv_r_q16) >> 22  # / R, Q8 -> Q2
            s_mid = (s + self.s_prev[ch]) >> 1
            if self.fill[ch] == 0:  # (re)started: an empty ring
                rf, rs, rp = self.ring_f[ch], self.ring_s[ch], self.ring_p[ch]
                for j in range(pc.box):
                    rf[j] = 0
                    rs[j] = 0
                    rp[j] = 0
                self.sum_f[ch] = 0
                self.sum_s[ch] = 0
                self.sum_p[ch] = 0
            # the mean over the last BOX cycles: dw/dt over BOX cycles, not one (the readings'
            # edge-timing noise enters BOX times less), P_hat and the slip over the same span
            j = self.k % pc.box
            self.sum_f[ch] += force_q2 - self.ring_f[ch][j]
            self.ring_f[ch][j] = force_q2
            self.sum_s[ch] += s_mid - self.ring_s[ch][j]
            self.ring_s[ch][j] = s_mid
            self.sum_p[ch] += brake_q2 - self.ring_p[ch][j]
            self.ring_p[ch][j] = brake_q2
            if self.fill[ch] < pc.box:
                self.fill[ch] += 1
            if (self.k - pc.lag - 1) % pc.dither_half >= pc.skip:  # the settled part only
                half = 1 << (pc.box_shift - 1) if pc.box_shift else 0
                self.acc_s[ch] += (self.sum_s[ch] + half) >> pc.box_shift
                self.acc_f[ch] += (self.sum_f[ch] + half) >> pc.box_shift
                self.acc_p[ch] += (self.sum_p[ch] + half) >> pc.box_shift
                self.acc_n[ch] += 1
                if self.fill[ch] < pc.box:
                    self.acc_ok[ch] = False
            dev = s_mid - self.y_m_q15[ch]  # the tracking error against the last y_m
            if dev < 0:
                dev = -dev
            if (dev << Q15_SHIFT) > pc.gate_q15 * self.s_hat_q15[ch]:
                self.acc_ok[ch] = False
            if (self.k - pc.lag) % pc.dither_half == 0:
                self._close_block(ch)
            if self.s_hat_q15[ch] < self.floor_q15:  # not below the prior of the friction now
                self.s_hat_q15[ch] = self.floor_q15
        else:
            self.fill[ch] = 0
        self.seen[ch] = True
        self.w_prev[ch] = wheel_raw
        self.s_prev[ch] = s
        self.p_prev[ch] = p_hat_q8
        sh = self.s_hat_q15[ch]
        target = sh + self.sign(ch, self.k) * ((sh * pc.dither_q15 + (1 << 14)) >> Q15_SHIFT) \
            if active else sh
        y = self.y_m_q15[ch]
        y += ((target - y) * pc.smooth_q15 + (1 << 14)) >> Q15_SHIFT
        self.y_m_q15[ch] = sat(y, 0, Q15)
        return self.y_m_q15[ch]
