"""Plant step speed: one vehicle, a batch of 1000, and scipy solve_ivp stepping (same RHS).

Run:  python benchmarks/bench_plant.py
Targets (issue: model): one vehicle >= 20,000 steps/s at a 1 ms step and >= 100x faster than
solve_ivp stepping; batch >= 1,000,000 vehicle-steps/s.

solve_ivp is measured twice, on the same equations: with a NumPy right-hand side written the
way peer Python simulators write theirs (checked here against the compiled one to 1e-12), and
with our compiled right-hand side, which leaves only solve_ivp's own per-call overhead.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.integrate import solve_ivp

from tiltquad_px4.model.actuators import motor_speed_command, servo_angle_target
from tiltquad_px4.model.dynamics import BatchPlant, Plant, rhs
from tiltquad_px4.model.linear import hover_trim
from tiltquad_px4.model.vehicle import load_vehicle

DT = 0.001


def rate(fn, n: int) -> float:
    fn(10)  # warm-up (numba compiles or loads its cache)
    t0 = time.perf_counter()
    fn(n)
    return n / (time.perf_counter() - t0)


def main() -> int:
    v = load_vehicle("aliv3")
    trim = hover_trim(v)
    pwm = np.round(trim.pwm)
    pwm[6] += 30  # a little yaw so the state is not trivial

    plant = Plant(v, DT)
    plant.reset(position=(0, 0, -5), at_trim=True)

    def single(n: int) -> None:
        for _ in range(n):
            plant.step(pwm)

    single_rate = rate(single, 100_000)

    nb = 1000
    batch = BatchPlant(v, nb, DT)
    batch.state[:] = plant.state
    pwmb = np.tile(pwm, (nb, 1))

    def batched(n: int) -> None:
        for _ in range(n):
            batch.step(pwmb)

    batch_rate = rate(batched, 300) * nb

    a = plant.arrays
    w_cmd = np.array([motor_speed_command(p, a.motors[i]) for i, p in enumerate(pwm[:4])])
    a_tgt = np.array([servo_angle_target(p, a.servos[j]) for j, p in enumerate(pwm[4:])])
    dx = np.empty(a.n_state)

    def f(_t: float, x: np.ndarray) -> np.ndarray:
        rhs(x, w_cmd, a_tgt, a.body, a.rotors, a.motors, a.servos, dx)
        return dx.copy()

    nm, ns = a.n_motors, a.n_servos
    inertia = v.inertia
    inv_inertia = np.linalg.inv(inertia)
    pos = np.array([r.position for r in v.rotors])
    spin = np.array([1.0 if r.spin == "ccw" else -1.0 for r in v.rotors])
    kt = np.array([r.propeller.kt for r in v.rotors])
    kq = np.array([r.propeller.kq for r in v.rotors])
    tau_m = np.array([r.motor.time_constant for r in v.rotors])
    tau_s = np.array([s.time_constant for s in v.servos])
    rate_s = np.array([s.rate_limit for s in v.servos])

    def f_numpy(_t: float, x: np.ndarray) -> np.ndarray:
        """Eqs. 2.4.1/2.5.14-2.5.17 + 2.3.4/2.3.5 in NumPy, as a peer simulator writes it."""
        q = x[6:10]
        w = x[10:13]
        om = x[13 : 13 + nm]
        phi2, phi4, th2, th4 = x[13 + nm : 13 + nm + ns]
        n = np.tile([0.0, 0.0, -1.0], (4, 1))
        n[1] = [-np.sin(th2) * np.cos(phi2), np.sin(phi2) * np.cos(th2),
                -np.cos(th2) * np.cos(phi2)]
        n[3] = [-np.sin(th4) * np.cos(phi4), np.sin(phi4) * np.cos(th4),
                -np.cos(th4) * np.cos(phi4)]
        thrust = (kt * om**2)[:, None] * n
        force = thrust.sum(axis=0)
        moment = (np.cross(pos, thrust) - (spin * kq * om**2)[:, None] * n).sum(axis=0)
        qw, qx, qy, qz = q
        rot = np.array([
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
            [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
            [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
        ])
        omega_mat = np.array([[0, -w[0], -w[1], -w[2]], [w[0], 0, w[2], -w[1]],
                              [w[1], -w[2], 0, w[0]], [w[2], w[1], -w[0], 0]])
        d = np.zeros_like(x)
        d[0:3] = x[3:6]
        d[3:6] = rot @ force / v.mass + np.array([0.0, 0.0, v.gravity])
        d[6:10] = 0.5 * omega_mat @ q
        d[10:13] = inv_inertia @ (moment - np.cross(w, inertia @ w))
        d[13 : 13 + nm] = (w_cmd - om) / tau_m
        d[13 + nm : 13 + nm + ns] = np.clip((a_tgt - x[13 + nm : 13 + nm + ns]) / tau_s,
                                            -rate_s, rate_s)
        return d

    probe = plant.state.copy()
    probe[13 + nm : 13 + nm + ns] = [0.1, -0.2, 0.15, -0.05]
    probe[10:13] = [0.3, -0.2, 0.5]
    assert np.allclose(f_numpy(0, probe), f(0, probe), rtol=1e-12, atol=1e-12)

    def ivp_with(fun):
        def run(n: int) -> None:
            x = plant.state.copy()
            t = 0.0
            for _ in range(n):
                x = solve_ivp(fun, (t, t + DT), x, method="RK45").y[:, -1]
                t += DT
        return run

    ivp_numpy_rate = rate(ivp_with(f_numpy), 300)
    ivp_rate = rate(ivp_with(f), 1000)

    print("plant step (actuators + dynamics + RK4), ALIV3, dt = 1 ms")
    print(f"  one vehicle (Plant.step):      {single_rate:12,.0f} steps/s "
          f"({single_rate * DT:,.0f}x real time)   target >= 20,000")
    print(f"  batch of {nb} (BatchPlant.step): {batch_rate:12,.0f} vehicle-steps/s"
          f"                target >= 1,000,000")
    print(f"  solve_ivp per step, NumPy RHS: {ivp_numpy_rate:12,.0f} steps/s (RK45, as peers do)")
    print(f"  solve_ivp per step, our RHS:   {ivp_rate:12,.0f} steps/s (RK45, compiled RHS)")
    ratio = single_rate / ivp_numpy_rate
    print(f"  one vehicle vs solve_ivp:      {ratio:12,.0f}x faster (NumPy RHS)"
          f"           target >= 100x")
    print(f"  one vehicle vs solve_ivp:      {single_rate / ivp_rate:12,.0f}x faster (compiled RHS:"
          " solve_ivp overhead alone)")
    ok = single_rate >= 20_000 and batch_rate >= 1_000_000 and ratio >= 100
    print("PASS" if ok else "BELOW TARGET")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
