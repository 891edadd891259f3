"""LQR trajectory tracker (nuPlan/NAVSIM style), batched over K reference trajectories.

Reference speed and curvature profiles are fitted once per reference by regularised least
squares (as NAVSIM's batch tracker does); each step then runs
- a one-step longitudinal LQR on speed (reference: the fitted speed `horizon` steps ahead), and
- a lateral LQR on [lateral error, heading error, steering] over `horizon` steps with the
  steering rate held constant, solved in closed form from cumulative sums (no per-step loops
  over the horizon), or
- a proportional stopping controller when both the speed and the reference are slow.
The closed loop (`BatchLQR.rollout`) is compiled with numba; `BatchLQR.controls` is its readable
per-step definition (a test checks one against the other number for number).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit

from hybridplan.scene import wrap_angle


@dataclass(frozen=True)
class LQRParams:
    q_longitudinal: float = 10.0
    r_longitudinal: float = 1.0
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)
    r_lateral: float = 1.0
    horizon_steps: int = 10
    jerk_penalty: float = 1e-4
    curvature_rate_penalty: float = 1e-2
    stopping_speed_mps: float = 0.2
    stopping_gain: float = 0.5


@lru_cache(maxsize=16)
def _speed_fit_matrix(n_disp: int, dt_s: float, jerk_penalty: float) -> np.ndarray:
    """M with x = M @ d: x = [v0, a_0 .. a_{n-2}] fitting displacements d (n,) along the heading.

    Model: displacement_k = dt * (v0 + dt * sum_{j<k} a_j); penalty jerk_penalty * ||diff(a)||².
    Projecting the 2D displacement on the heading loses nothing (the normal part does not depend
    on x), so the fit is one constant matrix for every candidate.
    """
    a = np.zeros((n_disp, n_disp))
    a[:, 0] = dt_s
    a[:, 1:] = dt_s * dt_s * np.tril(np.ones((n_disp, n_disp - 1)), -1)
    d = np.diff(np.eye(n_disp - 1), axis=0)
    reg = np.zeros((n_disp, n_disp))
    reg[1:, 1:] = jerk_penalty * d.T @ d
    return np.linalg.solve(a.T @ a + reg, a.T)


def fit_speed_profile(xy_m: np.ndarray, heading_rad: np.ndarray, dt_s: float, jerk_penalty: float) -> np.ndarray:
    """Fitted speed (K, T-1) for each displacement of the reference poses (K, T)."""
    disp = np.diff(xy_m, axis=1)
    along = disp[..., 0] * np.cos(heading_rad[:, :-1]) + disp[..., 1] * np.sin(heading_rad[:, :-1])
    m = _speed_fit_matrix(along.shape[1], float(dt_s), float(jerk_penalty))
    x = along @ m.T
    accel = x[:, 1:]
    return x[:, :1] + dt_s * np.concatenate([np.zeros((len(x), 1)), np.cumsum(accel, axis=1)], axis=1)


def fit_curvature_profile(heading_rad: np.ndarray, speed_mps: np.ndarray, dt_s: float,
                          curvature_rate_penalty: float) -> np.ndarray:
    """Fitted curvature (K, T-1): heading steps = curvature * speed * dt, penalising the curvature rate.

    Written in the curvatures themselves the normal equations are tridiagonal,
    (W² + λ/dt² DᵀD) κ = W Δh with W = diag(speed · dt), solved for all K at once (Thomas).
    """
    dh = wrap_angle(np.diff(heading_rad, axis=1))
    w = speed_mps * dt_s
    lam = curvature_rate_penalty / (dt_s * dt_s)
    return _tridiagonal_curvature(np.ascontiguousarray(w, dtype=np.float64),
                                  np.ascontiguousarray(w * dh, dtype=np.float64), float(lam))


@njit(cache=True)
def _tridiagonal_curvature(w, rhs, lam):
    """Solve (W² + λ DᵀD + 1e-9 I) κ = rhs row by row (Thomas algorithm); W = diag(w)."""
    k_n, n = w.shape
    kappa = np.empty((k_n, n))
    c_prime = np.empty(n)
    d_prime = np.empty(n)
    off = -lam
    for k in range(k_n):
        for i in range(n):
            d_rate = lam if (i == 0 or i == n - 1) else 2.0 * lam
            diag = w[k, i] * w[k, i] + d_rate + 1e-9
            if i == 0:
                c_prime[0] = off / diag
                d_prime[0] = rhs[k, 0] / diag
            else:
                m = diag - off * c_prime[i - 1]
                c_prime[i] = off / m
                d_prime[i] = (rhs[k, i] - off * d_prime[i - 1]) / m
        kappa[k, n - 1] = d_prime[n - 1]
        for i in range(n - 2, -1, -1):
            kappa[k, i] = d_prime[i] - c_prime[i] * kappa[k, i + 1]
    return kappa


class BatchLQR:
    """Per-step controls for K vehicles tracking K references sampled at `dt_s` (K, T)."""

    def __init__(self, ref_xy_m: np.ndarray, ref_heading_rad: np.ndarray, dt_s: float, wheelbase_m: float,
                 params: LQRParams):
        self.p = params
        self.dt = float(dt_s)
        self.wheelbase = float(wheelbase_m)
        self.ref_xy = ref_xy_m
        self.ref_heading = ref_heading_rad
        self.speed = fit_speed_profile(ref_xy_m, ref_heading_rad, dt_s, params.jerk_penalty)
        self.curvature = fit_curvature_profile(ref_heading_rad, self.speed, dt_s, params.curvature_rate_penalty)
        n_prof = self.speed.shape[1]
        h = params.horizon_steps
        steps = np.arange(ref_xy_m.shape[1])
        win = np.minimum(steps[:, None] + np.arange(h)[None], n_prof - 1)
        kappa = self.curvature[:, win]  # (K, T, H): curvature over each step's horizon
        # per-step arrays are stored (T, K) so that a step's slice is contiguous
        self._ref_speed = np.ascontiguousarray(self.speed[:, np.minimum(steps + h, n_prof - 1)].T)
        self._ref_x = np.ascontiguousarray(ref_xy_m[..., 0].T)
        self._ref_y = np.ascontiguousarray(ref_xy_m[..., 1].T)
        self._ref_h = np.ascontiguousarray(ref_heading_rad.T)
        self._cos_h = np.cos(self._ref_h)
        self._sin_h = np.sin(self._ref_h)
        # Over the horizon the distance per step is s_j = alpha + beta * j (alpha = v dt,
        # beta = a dt^2), so every horizon sum is a polynomial in (alpha, beta) whose
        # coefficients are constants or curvature-weighted sums fixed per reference and step.
        j = np.arange(h, dtype=np.float64)
        lower = j[None, :] < j[:, None]  # [k, j]: j < k
        kk, jj = np.meshgrid(j, j, indexing="ij")
        self._c = {
            "j1": j.sum(), "j2": (j * j).sum(),
            "p00": lower.sum(), "p_sym": (lower * (kk + jj)).sum(), "p11": (lower * kk * jj).sum(),
            "q0": (lower * jj).sum(), "q1": (lower * (kk * jj + jj * jj)).sum(), "q2": (lower * kk * jj * jj).sum(),
        }
        w0 = (lower * 1.0).sum(0)           # number of k > j
        w1 = (lower * kk).sum(0)            # sum of k > j
        self._k0 = np.ascontiguousarray(kappa.sum(-1).T)
        self._k1 = np.ascontiguousarray((kappa @ j).T)
        self._kt0 = np.ascontiguousarray((kappa @ w0).T)
        self._kt1 = np.ascontiguousarray((kappa @ (w1 + j * w0)).T)
        self._kt2 = np.ascontiguousarray((kappa @ (j * w1)).T)

    def rollout(self, state0: np.ndarray, vehicle, n_states: int) -> np.ndarray:
        """Closed loop of `controls` and the kinematic bicycle (`hybridplan.sim.bicycle.propagate`)
        for K vehicles: rear-axle states (6, K) = x, y, heading, speed, accel, steering at step 0
        → (n_states, 6, K).

        The same arithmetic as calling `controls` then `propagate` per step, compiled (numba) as one
        loop per vehicle: in numpy the ≈ 70 array operations per step, not the K-long arithmetic,
        cost the time.
        """
        p, c = self.p, self._c
        h = p.horizon_steps
        b_lon = h * self.dt
        consts = np.array([
            self.dt, self.wheelbase, float(h),
            b_lon * p.q_longitudinal / (b_lon * b_lon * p.q_longitudinal + p.r_longitudinal),
            *p.q_lateral, p.r_lateral, p.stopping_speed_mps, p.stopping_gain,
            self.dt / (self.dt + vehicle.accel_time_constant_s),
            self.dt * self.dt / (self.dt + vehicle.steering_time_constant_s), vehicle.max_steering_rad,
            c["j1"], c["j2"], c["p00"], c["p_sym"], c["p11"], c["q0"], c["q1"], c["q2"]], dtype=np.float64)
        per_step = np.stack([self._ref_speed, self._ref_x, self._ref_y, self._ref_h, self._cos_h, self._sin_h,
                             self._k0, self._k1, self._kt0, self._kt1, self._kt2])      # (11, T, K)
        return _rollout_kernel(np.ascontiguousarray(state0, dtype=np.float64), per_step, consts, int(n_states))

    def controls(self, step: int, x_m, y_m, heading_rad, speed_mps, steering_rad) -> tuple[np.ndarray, np.ndarray]:
        """(acceleration command, steering-rate command), each (K,), for the states at `step`."""
        p, dt, wb, c = self.p, self.dt, self.wheelbase, self._c
        h = p.horizon_steps
        v_ref = self._ref_speed[step]
        b_lon = h * dt
        accel = (b_lon * p.q_longitudinal / (b_lon * b_lon * p.q_longitudinal + p.r_longitudinal)) * (v_ref - speed_mps)

        dx = x_m - self._ref_x[step]
        dy = y_m - self._ref_y[step]
        lat0 = self._cos_h[step] * dy - self._sin_h[step] * dx
        head0 = wrap_angle(heading_rad - self._ref_h[step])
        al = dt * speed_mps
        be = (dt * dt) * accel
        aa, ab, bb = al * al, al * be, be * be
        s1 = al * h + be * c["j1"]
        s2 = al * c["j1"] + be * c["j2"]
        skap = al * self._k0[step] + be * self._k1[step]
        t1 = aa * c["p00"] + ab * c["p_sym"] + bb * c["p11"]
        t2 = aa * c["q0"] + ab * c["q1"] + bb * c["q2"]
        tk = aa * self._kt0[step] + ab * self._kt1[step] + bb * self._kt2[step]
        # final lateral state = c + b * u for a steering rate u held over the horizon
        steer_wb = steering_rad / wb
        c_lat = lat0 + head0 * s1 + steer_wb * t1 - tk
        c_head = wrap_angle(head0 + steer_wb * s1 - skap)
        b_lat = (dt / wb) * t2
        b_head = (dt / wb) * s2
        b_steer = h * dt
        q1, q2, q3 = p.q_lateral
        num = q1 * b_lat * c_lat + q2 * b_head * c_head + (q3 * b_steer) * steering_rad
        den = q1 * b_lat * b_lat + q2 * b_head * b_head + (q3 * b_steer * b_steer + p.r_lateral)
        steer_rate = -num / den

        stop = (v_ref <= p.stopping_speed_mps) & (speed_mps <= p.stopping_speed_mps)
        if stop.any():
            accel = np.where(stop, -p.stopping_gain * (speed_mps - v_ref), accel)
            steer_rate = np.where(stop, 0.0, steer_rate)
        return accel, steer_rate


@njit(cache=True)
def _rollout_kernel(state0, per_step, consts, n_states):
    """`BatchLQR.rollout`'s loop: `controls` then `bicycle.propagate`, element for element."""
    dt, wb, h, g_lon, q1, q2, q3, r_lat, stop_speed, stop_gain, a_gain, s_gain, max_steer = consts[:13]
    j1, j2, p00, p_sym, p11, q0, qq1, qq2 = consts[13:21]
    pi, two_pi = np.pi, 2.0 * np.pi
    k_n = state0.shape[1]
    out = np.empty((n_states, 6, k_n))
    out[0] = state0
    b_steer = h * dt
    den_const = q3 * b_steer * b_steer + r_lat
    dt_wb = dt / wb
    for k in range(k_n):
        x, y, heading, speed, acc, steering = (state0[0, k], state0[1, k], state0[2, k], state0[3, k],
                                               state0[4, k], state0[5, k])
        for t in range(n_states - 1):
            v_ref = per_step[0, t, k]
            accel = g_lon * (v_ref - speed)
            dx = x - per_step[1, t, k]
            dy = y - per_step[2, t, k]
            lat0 = per_step[4, t, k] * dy - per_step[5, t, k] * dx
            head0 = (heading - per_step[3, t, k] + pi) % two_pi - pi        # wrap_angle, written out for numba
            al = dt * speed
            be = (dt * dt) * accel
            aa, ab, bb = al * al, al * be, be * be
            s1 = al * h + be * j1
            s2 = al * j1 + be * j2
            skap = al * per_step[6, t, k] + be * per_step[7, t, k]
            t1 = aa * p00 + ab * p_sym + bb * p11
            t2 = aa * q0 + ab * qq1 + bb * qq2
            tk = aa * per_step[8, t, k] + ab * per_step[9, t, k] + bb * per_step[10, t, k]
            steer_wb = steering / wb
            c_lat = lat0 + head0 * s1 + steer_wb * t1 - tk
            c_head = (head0 + steer_wb * s1 - skap + pi) % two_pi - pi
            b_lat = dt_wb * t2
            b_head = dt_wb * s2
            num = q1 * b_lat * c_lat + q2 * b_head * c_head + (q3 * b_steer) * steering
            den = q1 * b_lat * b_lat + q2 * b_head * b_head + den_const
            rate = -num / den
            if v_ref <= stop_speed and speed <= stop_speed:
                accel = -stop_gain * (speed - v_ref)
                rate = 0.0
            acc_next = acc + a_gain * (accel - acc)
            steer_next = min(max(steering + s_gain * rate, -max_steer), max_steer)
            x, y, heading, speed = (x + al * np.cos(heading), y + al * np.sin(heading),
                                    heading + al * np.tan(steering) / wb, speed + acc_next * dt)
            acc, steering = acc_next, steer_next
            out[t + 1, 0, k] = x
            out[t + 1, 1, k] = y
            out[t + 1, 2, k] = heading
            out[t + 1, 3, k] = speed
            out[t + 1, 4, k] = acc
            out[t + 1, 5, k] = steering
    return out
