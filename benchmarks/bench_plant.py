"""Plant step speed: one vehicle, a batch of 1000, and scipy solve_ivp stepping (same RHS).

Run:  python benchmarks/bench_plant.py [--results FILE]
Targets: one vehicle >= 20,000 steps/s at a 1 ms step and >= 100x faster than
solve_ivp stepping; batch >= 1,000,000 vehicle-steps/s.

solve_ivp is measured twice, on the same equations: with a NumPy right-hand side written the
way peer Python simulators write theirs (checked here against the compiled one to 1e-12), and
with our compiled right-hand side, which leaves only solve_ivp's own per-call overhead.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _results import Target, add_results_option, write_results
from scipy.integrate import solve_ivp

from tiltquad_px4.model.actuators import motor_speed_command, servo_angle_target
from tiltquad_px4.model.dynamics import BatchPlant, Plant, rhs
from tiltquad_px4.model.linear import hover_trim
from tiltquad_px4.model.vehicle import load_vehicle

DT = 0.001
NB = 1000  #: vehicles in the batch


def rate(fn, n: int) -> float:
    fn(10)  # warm-up (numba compiles or loads its cache)
    t0 = time.perf_counter()
    fn(n)
    return n / (time.perf_counter() - t0)


def single_rate(plant: Plant, pwm: np.ndarray) -> float:
    """Steps/s of one vehicle through ``Plant.step``."""

    def single(n: int) -> None:
        for _ in range(n):
            plant.step(pwm)

    return rate(single, 100_000)


def batch_rate(v, plant: Plant, pwm: np.ndarray, nb: int) -> float:
    """Vehicle-steps/s of ``nb`` vehicles through ``BatchPlant.step``."""
    batch = BatchPlant(v, nb, DT)
    batch.state[:] = plant.state
    pwmb = np.tile(pwm, (nb, 1))

    def batched(n: int) -> None:
        for _ in range(n):
            batch.step(pwmb)

    return rate(batched, 300) * nb


def compiled_rhs(plant: Plant, pwm: np.ndarray):
    """The model's compiled right-hand side at fixed commands, as a solve_ivp function."""
    a = plant.arrays
    w_cmd = np.array([motor_speed_command(p, a.motors[i]) for i, p in enumerate(pwm[:4])])
    a_tgt = np.array([servo_angle_target(p, a.servos[j]) for j, p in enumerate(pwm[4:])])
    dx = np.empty(a.n_state)

    def f(_t: float, x: np.ndarray) -> np.ndarray:
        rhs(x, w_cmd, a_tgt, a.body, a.rotors, a.motors, a.servos, dx)
        return dx.copy()

    return f, w_cmd, a_tgt


def numpy_rhs(v, plant: Plant, w_cmd: np.ndarray, a_tgt: np.ndarray):
    """The same equations in NumPy, the way peer Python simulators write them."""
    a = plant.arrays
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
    drag = np.array(v.drag.coefficients)                       # 1/2 rho cd A per body axis

    def f_numpy(_t: float, x: np.ndarray) -> np.ndarray:
        """Eqs. 2.4.1/2.5.14-2.5.17 (with body drag) + 2.3.4/2.3.5 in NumPy, as a peer
        simulator writes it."""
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
        qw, qx, qy, qz = q
        rot = np.array([
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
            [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
            [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
        ])
        airspeed = rot.T @ x[3:6]                              # body axes, calm air
        force = thrust.sum(axis=0) - drag * np.abs(airspeed) * airspeed
        moment = (np.cross(pos, thrust) - (spin * kq * om**2)[:, None] * n).sum(axis=0)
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

    return f_numpy


def ivp_rate(plant: Plant, fun, n: int) -> float:
    """Steps/s of scipy ``solve_ivp`` (RK45) called once per 1 ms step on ``fun``."""

    def run(k: int) -> None:
        x = plant.state.copy()
        t = 0.0
        for _ in range(k):
            x = solve_ivp(fun, (t, t + DT), x, method="RK45").y[:, -1]
            t += DT

    return rate(run, n)


def measure() -> dict[str, float]:
    """All figures of this benchmark."""
    v = load_vehicle("aliv3")
    trim = hover_trim(v)
    pwm = np.round(trim.pwm)
    pwm[6] += 30  # a little yaw so the state is not trivial
    plant = Plant(v, DT)
    plant.reset(position=(0, 0, -5), trim=trim)
    one = single_rate(plant, pwm)
    batch = batch_rate(v, plant, pwm, NB)
    f, w_cmd, a_tgt = compiled_rhs(plant, pwm)
    f_numpy = numpy_rhs(v, plant, w_cmd, a_tgt)
    nm, ns = plant.arrays.n_motors, plant.arrays.n_servos
    probe = plant.state.copy()
    probe[13 + nm : 13 + nm + ns] = [0.1, -0.2, 0.15, -0.05]
    probe[10:13] = [0.3, -0.2, 0.5]
    assert np.allclose(f_numpy(0, probe), f(0, probe), rtol=1e-12, atol=1e-12)
    ivp_numpy = ivp_rate(plant, f_numpy, 300)
    ivp_ours = ivp_rate(plant, f, 1000)
    return {"single_steps_per_s": one, "batch_vehicle_steps_per_s": batch,
            "solve_ivp_numpy_rhs_steps_per_s": ivp_numpy,
            "solve_ivp_compiled_rhs_steps_per_s": ivp_ours,
            "speedup_vs_solve_ivp_numpy_rhs": one / ivp_numpy,
            "speedup_vs_solve_ivp_compiled_rhs": one / ivp_ours}


def report(fig: dict[str, float]) -> None:
    one, ivp_numpy = fig["single_steps_per_s"], fig["solve_ivp_numpy_rhs_steps_per_s"]
    print("plant step (actuators + dynamics + RK4), ALIV3, dt = 1 ms")
    print(f"  one vehicle (Plant.step):      {one:12,.0f} steps/s "
          f"({one * DT:,.0f}x real time)   target >= 20,000")
    print(f"  batch of {NB} (BatchPlant.step): {fig['batch_vehicle_steps_per_s']:12,.0f} "
          "vehicle-steps/s                target >= 1,000,000")
    print(f"  solve_ivp per step, NumPy RHS: {ivp_numpy:12,.0f} steps/s (RK45, as peers do)")
    print(f"  solve_ivp per step, our RHS:   {fig['solve_ivp_compiled_rhs_steps_per_s']:12,.0f}"
          " steps/s (RK45, compiled RHS)")
    print(f"  one vehicle vs solve_ivp:      {fig['speedup_vs_solve_ivp_numpy_rhs']:12,.0f}x "
          "faster (NumPy RHS)           target >= 100x")
    print(f"  one vehicle vs solve_ivp:      {fig['speedup_vs_solve_ivp_compiled_rhs']:12,.0f}x "
          "faster (compiled RHS: solve_ivp overhead alone)")


TARGETS = [Target("single_steps_per_s", ">=", 20_000),
           Target("batch_vehicle_steps_per_s", ">=", 1_000_000),
           Target("speedup_vs_solve_ivp_numpy_rhs", ">=", 100)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_results_option(ap, "bench_plant")
    args = ap.parse_args()
    fig = measure()
    report(fig)
    import numba

    try:
        layer = numba.threading_layer()      # known once a parallel kernel has run
    except ValueError:
        layer = None
    ok = write_results(args.results, "bench_plant", fig, TARGETS,
                       {"dt_s": DT, "batch_size": NB, "numba_threads": numba.get_num_threads(),
                        "numba_threading_layer": layer})
    print("PASS" if ok else "BELOW TARGET")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
