"""The batched closed loop: N samples of one scenario, each with its own vehicle parameters,
sensor noise, seed and wind, advanced together in compiled code (:mod:`.batch_kernels`).

What a robustness campaign asks: how does the shipped design - the LQR and the estimators
designed and tuned for the nominal vehicle file - fly a vehicle that differs from the file?  So
the controller of every sample is designed once on the ``nominal`` vehicle (or given per sample,
e.g. a deliberately fragile design), while each sample's plant, sensors and wind are its own.

Each sample draws its noise from its own generators, seeded by its seed alone and consumed in
the order :class:`~tiltquad_px4.sim.simulator.Simulation` consumes them (sensors from
``default_rng(seed)``, the GPS from ``default_rng((seed, 7))``, the turbulence from
``default_rng((seed, 11))``): a sample gives the same result in any batch, at any position, and
the same as ``Simulation(vehicle, scenario, seed=seed, model_vehicle=nominal)``.  The metrics of
every sample are ``sim run``'s metrics.json (:func:`~tiltquad_px4.sim.run_metrics.run_metrics`
on the sample's traces).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.gnc.control import LqrController, LqrWeights, design_lqr
from tiltquad_px4.gnc.estimation import Q_EKF, R_EKF, ComplementaryGains
from tiltquad_px4.gnc.estimation import QuaternionAttitudeFilter as _Qf
from tiltquad_px4.model.actuators import servo_angle_target
from tiltquad_px4.model.dynamics import R_KT, WS_ROWS, PlantArrays, initial_state
from tiltquad_px4.model.linear import LinearModel, linearize
from tiltquad_px4.model.rotations import euler_from_quaternion, rotation_matrix
from tiltquad_px4.model.sensors import Accelerometer, Barometer, Magnetometer, noise_sigma
from tiltquad_px4.model.vehicle import Vehicle
from tiltquad_px4.model.wind import Wind, wind_series
from tiltquad_px4.sim import batch_kernels as bk
from tiltquad_px4.sim.run_metrics import run_metrics
from tiltquad_px4.sim.scenarios import Scenario
from tiltquad_px4.sim.simulator import ReferenceGenerator, SimConfig

__all__ = ["BatchController", "lqr_controller", "simulate_batch", "with_noise_scale"]

_EST_CODE = {"improved": bk.EST_IMPROVED, "accel-aided": bk.EST_ACCEL,
             "thesis": bk.EST_THESIS, "truth": bk.EST_TRUTH}
_TC_CODE = {"estimate": bk.TC_ESTIMATE, "reference": bk.TC_REFERENCE, "off": bk.TC_OFF}


@dataclass(frozen=True)
class BatchController:
    """The LQR of one sample (eq. 4.1.1): trim PWM (n_act), the gain on the non-altitude
    states and the altitude gain (n_act x 12, zero columns where they do not act), the tilt
    feed-forward (n_act x 12) and where the design came from."""

    trim_pwm: np.ndarray
    k_rest: np.ndarray
    k_alt: np.ndarray
    feedforward: np.ndarray
    source: str


def lqr_controller(model: Vehicle | LinearModel, weights: LqrWeights,
                   gain_scale: float = 1.0) -> BatchController:
    """The simulator's LQR designed on ``model`` (eqs. 4.3.2-4.3.4 with ``weights``), every
    gain times ``gain_scale`` (0.5: the halved gains of a fragile design)."""
    lin = model if isinstance(model, LinearModel) else linearize(model)
    design = design_lqr(lin.A, lin.B, weights)
    lqr = LqrController(design, lin.trim.pwm, lin.trim.pwm, lin.trim.pwm)
    alt = list(design.altitude.states)
    k_rest = np.array(lqr.K, dtype=float)
    k_rest[:, alt] = 0.0
    k_alt = np.zeros_like(k_rest)
    k_alt[:, alt] = design.altitude.K
    src = weights.source if gain_scale == 1.0 else f"{weights.source}, gains x{gain_scale:g}"
    ff = np.array([lqr.feedforward(unit) for unit in np.eye(12)]).T
    return BatchController(np.asarray(lin.trim.pwm, dtype=float), gain_scale * k_rest,
                           gain_scale * k_alt, ff, src)


def with_noise_scale(vehicle: Vehicle, scale: float) -> Vehicle:
    """``vehicle`` with every sensor's noise (IMU densities, magnetometer, barometer and GPS
    sigmas) times ``scale``."""
    if scale == 1.0:
        return vehicle
    if not scale >= 0.0 or not math.isfinite(scale):
        raise UserError(f"noise_scale: {scale!r} must be a finite number >= 0")
    s = vehicle.sensors
    rep = dataclasses.replace
    sensors = rep(s, accelerometer=rep(s.accelerometer,
                                       noise_density=s.accelerometer.noise_density * scale),
                  gyroscope=rep(s.gyroscope, noise_density=s.gyroscope.noise_density * scale),
                  magnetometer=rep(s.magnetometer, noise_rms=s.magnetometer.noise_rms * scale),
                  barometer=rep(s.barometer, noise_rms=s.barometer.noise_rms * scale),
                  gps=rep(s.gps, position_noise=tuple(x * scale for x in s.gps.position_noise),
                          velocity_noise=s.gps.velocity_noise * scale))
    return rep(vehicle, sensors=sensors)


def _per_sample(value: Any, n: int, what: str) -> list:
    """One value for all samples, or a sequence of n."""
    if isinstance(value, (list, tuple)):
        if len(value) != n:
            raise UserError(f"{what}: {len(value)} values for {n} samples")
        return list(value)
    return [value] * n


def _steps(plant_rate: float, rate: float, what: str) -> int:
    n = plant_rate / rate
    if rate <= 0 or abs(n - round(n)) > 1e-9:
        raise UserError(f"{what}: {rate:g} Hz does not divide the plant rate {plant_rate:g} Hz")
    return int(round(n))


@dataclass
class _Schedule:
    """What happens in every attitude period, the same for every sample."""

    ntick: int
    n_periods: int
    n_rec: int
    n_alt: int
    steps: np.ndarray          #: (periods, ntick) int8: IMU / magnetometer / barometer bits
    draws: np.ndarray          #: (periods,) normal deviates each period consumes
    refs: np.ndarray           #: (periods, 12) x_ref
    ref_changed: np.ndarray    #: (periods,) the reference differs from the last period's
    alt_tick: np.ndarray       #: (periods,) the altitude loop runs
    gps_call: np.ndarray       #: (periods,) index of the GPS call, -1 none
    gps_fix: np.ndarray        #: (periods,) the call whose truth the fix reports, -1 none
    gps_fixno: np.ndarray      #: (periods,) index of the fix (its six deviates)
    kfm_ok: np.ndarray         #: (periods,) the delayed fix finds its filter state
    depth: int                 #: periods between a fix's truth and now, -1: no GPS fusion
    n_fixes: int
    n_align: int               #: deviates of the pre-flight alignment


def _schedule(v: Vehicle, scenario: Scenario, cfg: SimConfig) -> _Schedule:
    """The simulator's sensor, reference, altitude-loop and GPS timetable (_ClosedLoop)."""
    s, pr = v.sensors, cfg.plant_rate
    ntick = _steps(pr, cfg.attitude_rate, "attitude_rate")
    n_imu = _steps(pr, s.accelerometer.rate, "accelerometer rate")
    if _steps(pr, s.gyroscope.rate, "gyroscope rate") != n_imu:
        raise UserError("gyroscope rate: the batch needs the accelerometer's rate")
    n_mag = _steps(pr, s.magnetometer.rate, "magnetometer rate")
    n_baro = _steps(pr, s.barometer.rate, "barometer rate")
    if n_imu > ntick:
        raise UserError("accelerometer rate: lower than the attitude rate")
    dt = 1.0 / pr
    n_total = int(round(scenario.duration / dt))
    n_periods = -(-n_total // ntick)
    ks = np.arange(n_periods * ntick).reshape(n_periods, ntick) + 1
    steps = (((ks % n_imu) == 0) * bk.SCHED_IMU + ((ks % n_mag) == 0) * bk.SCHED_MAG
             + ((ks % n_baro) == 0) * bk.SCHED_BARO).astype(np.int8)
    draws = (6 * ((steps & bk.SCHED_IMU) != 0).sum(1) + 3 * ((steps & bk.SCHED_MAG) != 0).sum(1)
             + ((steps & bk.SCHED_BARO) != 0).sum(1))
    if not (steps[0] & bk.SCHED_MAG).any():
        draws[0] += 3                       # no magnetometer sample yet: one at the end
    tick_dt = ntick * dt
    refgen = ReferenceGenerator(scenario)
    refs = np.zeros((n_periods, 12))
    changed = np.zeros(n_periods, dtype=np.bool_)
    last: list = []
    for k in range(n_periods):
        ref = refgen.update((k + 1) * ntick * dt, tick_dt)
        refs[k, 6:12] = [ref[name] for name in ReferenceGenerator.ORDER]
        vals = [ref[name] for name in ReferenceGenerator.ORDER]
        changed[k] = vals != last
        last = vals
    n_alt = int(round(cfg.attitude_rate / cfg.altitude_rate))
    alt_tick = (np.arange(n_periods) % n_alt) == 0
    sch = _Schedule(ntick, n_periods, _steps(pr, cfg.record_rate, "record_rate"), n_alt, steps,
                    draws, refs, changed, alt_tick, *_gps_schedule(v, cfg, n_periods, ntick, dt),
                    n_align=3 * max(1, int(s.accelerometer.rate)) + 3 * max(1, int(
                        s.magnetometer.rate)))
    return sch


def _gps_schedule(v: Vehicle, cfg: SimConfig, n_periods: int, ntick: int, dt: float):
    """GPS calls, fixes (sensors.Gps's buffer rule) and the model-aided filter's delayed
    fusion (ModelAidedAltitudeKf's history rule), emulated on times alone."""
    call = np.full(n_periods, -1, dtype=np.int64)
    fix = np.full(n_periods, -1, dtype=np.int64)
    fixno = np.full(n_periods, -1, dtype=np.int64)
    ok = np.zeros(n_periods, dtype=np.bool_)
    if not cfg.altitude_gps:
        return call, fix, fixno, ok, -1, 0
    g = v.sensors.gps
    n_gps = _steps(cfg.plant_rate, g.rate, "GPS rate")
    buf: deque = deque()
    hist: list = []
    t_kf, n_call, n_fix, depth = 0.0, 0, 0, -1
    for k in range(n_periods):
        t_kf += ntick * dt
        hist.append((t_kf, k))
        while len(hist) > 1 and hist[0][0] < t_kf - g.delay - 1e-6:
            hist.pop(0)
        step = (k + 1) * ntick
        if step % n_gps >= ntick:
            continue
        t = step * dt
        buf.append((t, n_call))
        call[k] = n_call
        n_call += 1
        chosen = None
        while buf and buf[0][0] <= t - g.delay + 1e-9:
            chosen = buf.popleft()
        if chosen is None:
            continue
        buf.appendleft(chosen)
        fix[k], fixno[k] = chosen[1], n_fix
        n_fix += 1
        if abs(hist[0][0] - (t_kf - g.delay)) <= 1e-6:
            ok[k] = True
            d = k - hist[0][1]
            if depth not in (-1, d):
                raise UserError("GPS delay: the batch needs a whole number of attitude periods")
            depth = d
    return call, fix, fixno, ok, depth, n_fix


def _sensor_row(v: Vehicle, cfg: SimConfig, h0: float) -> np.ndarray:
    """The P_* row of one sample: its sensors and the filter constants derived from them
    (the simulator's _make_estimators)."""
    s, sp = v.sensors, np.zeros(bk.P_LEN)
    a, gy, m, b, gps = s.accelerometer, s.gyroscope, s.magnetometer, s.barometer, s.gps
    sp[bk.P_ACC_SIG] = noise_sigma(a.noise_density, a.bandwidth)
    sp[bk.P_ACC_RNG], sp[bk.P_ACC_RES] = a.range, a.resolution
    sp[bk.P_ACC_POS:bk.P_ACC_POS + 3] = a.position
    sp[bk.P_GYR_SIG] = noise_sigma(gy.noise_density, gy.bandwidth)
    sp[bk.P_GYR_RNG], sp[bk.P_GYR_RES] = gy.range, gy.resolution
    sp[bk.P_GYR_BIAS:bk.P_GYR_BIAS + 3] = gy.bias
    sp[bk.P_MAG_SIG], sp[bk.P_MAG_RNG], sp[bk.P_MAG_RES] = m.noise_rms, m.range, m.resolution
    f = np.asarray(m.field_ned, dtype=float)
    sp[bk.P_FIELD:bk.P_FIELD + 3] = f
    sp[bk.P_FIELD_DIR:bk.P_FIELD_DIR + 3] = f / np.linalg.norm(f)
    sp[bk.P_HFIELD] = float(np.hypot(f[0], f[1]))
    sp[bk.P_BARO_SIG], sp[bk.P_BARO_MIN], sp[bk.P_BARO_MAX] = (b.noise_rms, b.range_min,
                                                              b.range_max)
    sp[bk.P_BARO_RES], sp[bk.P_P0], sp[bk.P_HOME] = (b.resolution, b.sea_level_pressure,
                                                    cfg.home_altitude)
    sp[bk.P_GPS_SZ], sp[bk.P_GPS_SV] = gps.position_noise[2], gps.velocity_noise
    baro = Barometer(b, np.random.default_rng(0), home_altitude=cfg.home_altitude)
    grad = float(abs(baro.ideal(-h0 - 0.5) - baro.ideal(-h0 + 0.5)))
    accel_density = sp[bk.P_ACC_SIG] / math.sqrt(a.rate)
    sp[bk.P_KFT_R] = 400.0 / grad ** 2
    sp[bk.P_KFA_R] = (b.noise_rms / grad) ** 2
    sp[bk.P_KFA_Q] = accel_density ** 2
    sp[bk.P_KFM_RB] = (math.hypot(b.noise_rms, b.resolution / math.sqrt(12)) / grad) ** 2
    sp[bk.P_KFM_AD2] = accel_density ** 2
    n = cfg.altitude_noise
    sp[bk.P_KFM_Q:bk.P_KFM_Q + 3] = (n.model_noise ** 2, n.scale_walk ** 2, n.bias_walk ** 2)
    sp[bk.P_GPS_RH], sp[bk.P_GPS_RV] = gps.position_noise[2] ** 2, gps.velocity_noise ** 2
    sp[bk.P_G] = v.gravity
    cg = ComplementaryGains()
    sp[bk.P_QF_KMAG], sp[bk.P_QF_KACC], sp[bk.P_QF_KBIAS] = cg.k_mag, cg.k_acc, cg.k_bias
    sp[bk.P_QF_GATE], sp[bk.P_QF_T0], sp[bk.P_QF_BOOST] = (cg.acc_gate, cg.startup_s,
                                                          cg.startup_factor)
    sp[bk.P_EKF_Q:bk.P_EKF_Q + 3] = Q_EKF
    sp[bk.P_EKF_R:bk.P_EKF_R + 8] = R_EKF
    return sp


def _initial_estimates(v: Vehicle, sp: np.ndarray, x0: np.ndarray, h0: float, cfg: SimConfig,
                       rng: np.random.Generator) -> np.ndarray:
    """The E_* row at take-off: the pre-flight alignment (TRIAD on one second of samples,
    drawn from ``rng`` as the simulator's _align draws them) and every filter's start."""
    s, g = v.sensors, v.gravity
    R = rotation_matrix(x0[6:10])
    acc_s, mag_s = Accelerometer(s.accelerometer, rng), Magnetometer(s.magnetometer, rng)
    n_a = max(1, int(s.accelerometer.rate))
    n_m = max(1, int(s.magnetometer.rate))
    f = np.tile(R.T @ np.array([0.0, 0.0, -g]), (n_a, 1))
    acc = acc_s.sample(f, np.zeros((n_a, 3)), np.zeros((n_a, 3))).mean(axis=0)
    mag = mag_s.sample(np.broadcast_to(R, (n_m, 3, 3))).mean(axis=0)
    qf = _Qf(g, s.magnetometer.field_ned)
    qf.initialise(acc, mag)
    e = np.zeros(bk.E_LEN)
    e[bk.E_Q:bk.E_Q + 4] = qf.q
    e[bk.E_EKF_X:bk.E_EKF_X + 3] = euler_from_quaternion(qf.q)
    e[bk.E_EKF_P:bk.E_EKF_P + 9] = np.eye(3).ravel()
    e[bk.E_KFT_X:bk.E_KFT_X + 2] = (0.0, h0)
    e[bk.E_KFT_P:bk.E_KFT_P + 4] = np.eye(2).ravel()
    e[bk.E_KFA_X:bk.E_KFA_X + 3] = (h0, 0.0, 0.0)
    e[bk.E_KFA_P:bk.E_KFA_P + 9] = np.diag([1e-4, 1e-4, 0.0]).ravel()
    n = cfg.altitude_noise
    e[bk.E_KFM_X:bk.E_KFM_X + 4] = (h0, 0.0, 0.0, 0.0)
    e[bk.E_KFM_P:bk.E_KFM_P + 16] = np.diag([1e-4, 1e-4, n.scale0 ** 2, n.bias0 ** 2]).ravel()
    e[bk.E_V_PREV:bk.E_V_PREV + 2] = x0[3:5]
    e[bk.E_BARO_H] = h0
    return e


def simulate_batch(scenario: Scenario, vehicles: Sequence[Vehicle], seeds: Sequence[int], *,
                   noise_scale: float | Sequence[float] | None = None,
                   wind: Wind | Sequence[Wind | None] | None = None,
                   controller: BatchController | Sequence[BatchController] | None = None,
                   progress: Callable[[float], None] | None = None,
                   nominal: Vehicle | None = None, config: SimConfig | None = None,
                   block: int = 512, saturation: bool = False,
                   extra: Callable[[dict, int], dict] | None = None) -> list[dict]:
    """Fly ``scenario`` with every (vehicle, seed) sample; one metrics.json dict per sample.

    Parameters
    ----------
    scenario : Scenario
    vehicles, seeds : sequences of equal length
        Each sample's plant and seed.
    noise_scale : float or sequence, optional
        Sensor noise of each sample relative to its vehicle file (:func:`with_noise_scale`).
    wind : Wind or sequence, optional
        Each sample's wind (default: the scenario's ``[wind]``).
    controller : BatchController or sequence, optional
        The LQR of every sample, or of each; default :func:`lqr_controller` on ``nominal``
        with ``config.weights``.
    progress : callable, optional
        Called with the fraction done after every stretch of periods.
    nominal : Vehicle, optional
        The vehicle the autopilot was designed for (trim, LQR, thrust model); default the
        first sample's.
    config : SimConfig
        Rates and estimator as in ``sim run`` (the batch flies the LQR only).
    block : int
        Samples advanced together (bounds the memory of the traces).
    saturation : bool
        Add ``saturation_s`` to every dict: the longest time [s] each actuator (by name)
        was commanded at its PWM limit without a break, and ``max`` over them.
    extra : callable, optional
        ``extra(rec, i)`` adds its dict to sample ``i``'s metrics; ``rec`` holds the sample's
        traces as the channels of a recording read back (``/truth/state``, ``/reference``,
        ``/actuators/pwm``), as :func:`~tiltquad_px4.recording.read_recording` gives them.
    """
    config = config if config is not None else SimConfig()
    n = len(vehicles)
    if len(seeds) != n:
        raise UserError(f"seeds: {len(seeds)} seeds for {n} vehicles")
    config.check()
    if config.controller != "lqr":
        raise UserError("controller: the batched closed loop flies the LQR only")
    if n == 0:
        return []
    nominal = nominal if nominal is not None else vehicles[0]
    lin = linearize(nominal)
    ctrls = _per_sample(controller, n, "controller")
    if ctrls[0] is None:
        ctrls = [lqr_controller(lin, config.weights)] * n
    scales = [1.0 if s is None else float(s) for s in _per_sample(noise_scale, n, "noise_scale")]
    winds = [scenario.wind if w is None else w for w in _per_sample(wind, n, "wind")]
    sched = _schedule(nominal, scenario, config)
    out: list[dict] = []
    for b0 in range(0, n, block):
        sl = slice(b0, min(n, b0 + block))

        def part(frac: float, b0: int = b0, m: int = sl.stop - sl.start) -> None:
            if progress is not None:
                progress((b0 + frac * m) / n)

        extra_b = None if extra is None else (lambda rec, i, b0=b0: extra(rec, b0 + i))
        out += _run_block(scenario, config, sched, lin, nominal, list(vehicles[sl]),
                          [int(s) for s in seeds[sl]], scales[sl], winds[sl], ctrls[sl], part,
                          saturation, extra=extra_b)
    return out


def _stack_plants(vs: list[Vehicle], nominal: Vehicle) -> list[PlantArrays]:
    arrs = [PlantArrays(v) for v in vs]
    for v, a in zip(vs, arrs):
        if (a.n_motors, a.n_servos) != (nominal.n_motors, nominal.n_servos):
            raise UserError(f"vehicle {v.name}: {a.n_motors} motors and {a.n_servos} servos, "
                            f"the nominal {nominal.name} has {nominal.n_motors} and "
                            f"{nominal.n_servos}")
    return arrs


def _block_arrays(scenario: Scenario, cfg: SimConfig, sched: _Schedule, lin: LinearModel,
                  nominal: Vehicle, vs: list[Vehicle], seeds: list[int],
                  winds: list[Wind | None], ctrls: list[BatchController]) -> tuple:
    """State, parameters and thrust model of a block of samples, and their sensor streams."""
    arrs = _stack_plants(vs, nominal)
    nb, nm, ns = len(vs), nominal.n_motors, nominal.n_servos
    na = nm + ns
    h0 = -scenario.initial_position[2]
    x0 = [initial_state(a, scenario.initial_position, scenario.initial_euler,
                        motor_speeds=lin.trim.omega, servo_pwm=lin.trim.pwm[nm:]) for a in arrs]
    rngs = [np.random.default_rng(s) for s in seeds]
    sp = np.array([_sensor_row(v, cfg, h0) for v in vs])
    e = np.array([_initial_estimates(v, sp[i], x0[i], h0, cfg, rngs[i])
                  for i, v in enumerate(vs)])
    trim = np.array([c.trim_pwm for c in ctrls])
    tm_arr = PlantArrays(nominal)
    servo_pwm = np.asarray(lin.trim.pwm, dtype=float)[nm:]
    angles = np.array([servo_angle_target(float(h), tm_arr.servos[j])
                       for j, h in enumerate(servo_pwm)])
    xs = np.array(x0)
    state = (xs, np.zeros((nb, 6)), np.zeros((nb, WS_ROWS, xs.shape[1])),
             np.zeros((nb, sched.ntick, 19)), e, trim.copy(), np.zeros((nb, na)),
             np.zeros((nb, na)), np.tile(np.round(servo_pwm), (nb, 1)),
             np.tile(np.asarray(lin.trim.omega, dtype=float), (nb, 1)),
             np.tile(servo_pwm, (nb, 1)), np.tile(angles, (nb, 1)), np.tile(angles, (nb, 1)),
             np.zeros((nb, 3)), np.zeros((nb, max(sched.depth + 1, 1), bk.H_LEN)),
             np.zeros((nb, max(int(sched.gps_call.max()) + 1, 1), 2)), np.zeros((nb, 3, 3)))
    wind = np.zeros((nb, 0, 3))
    if any(w is not None and not w.calm for w in winds):
        wind = np.zeros((nb, sched.n_periods + 1, 3))
        tick_dt = sched.ntick / cfg.plant_rate
        for i, w in enumerate(winds):
            if w is not None and not w.calm:
                wind[i] = wind_series(w, sched.n_periods + 1, tick_dt,
                                      np.random.default_rng((seeds[i], 11)))
    params = (np.array([a.body for a in arrs]), np.array([a.rotors for a in arrs]),
              np.array([a.motors for a in arrs]), np.array([a.servos for a in arrs]), sp, trim,
              np.array([c.k_rest for c in ctrls]), np.array([c.k_alt for c in ctrls]),
              np.array([c.feedforward for c in ctrls]), wind)
    kt = tm_arr.rotors[:, R_KT] * (1.0 + float(cfg.thrust_model_error))
    tm = (kt, float(nominal.mass), tm_arr.rotors, tm_arr.motors, tm_arr.servos)
    gps = np.array([np.random.default_rng((s, 7)).standard_normal(6 * sched.n_fixes)
                    for s in seeds]).reshape(nb, 6 * sched.n_fixes)
    return state, params, tm, rngs, gps


#: threads drawing the samples' normal deviates (numpy's generators release the GIL)
_THREADS = 2


def _draw(pool: ThreadPoolExecutor, rngs: list[np.random.Generator], out: np.ndarray) -> None:
    """Fill row i of ``out`` from generator i, the rows shared out over the pool."""
    def fill(rows: range) -> None:
        for i in rows:
            rngs[i].standard_normal(out=out[i])

    n = len(rngs)
    parts = [range(j * n // _THREADS, (j + 1) * n // _THREADS) for j in range(_THREADS)]
    list(pool.map(fill, parts))


def _run_block(scenario: Scenario, cfg: SimConfig, sched: _Schedule, lin: LinearModel,
               nominal: Vehicle, vehicles: list[Vehicle], seeds: list[int],
               scales: list[float], winds: list[Wind | None], ctrls: list[BatchController],
               progress: Callable[[float], None], saturation: bool = False,
               chunk: int = 40, extra: Callable[[dict, int], dict] | None = None) -> list[dict]:
    """One block of samples from take-off to the end, then their metrics."""
    wall0 = time.perf_counter()
    vs = [with_noise_scale(v, s) for v, s in zip(vehicles, scales)]
    state, params, tm, rngs, gps = _block_arrays(scenario, cfg, sched, lin, nominal, vs, seeds,
                                                 winds, ctrls)
    nb, nm = len(vs), nominal.n_motors
    na = nm + nominal.n_servos
    n_rec_total = sched.n_periods * sched.ntick // sched.n_rec
    traces = (np.zeros((nb, n_rec_total, bk.N_TRUTH_TRACE)),
              np.zeros((nb, sched.n_periods, bk.N_EST_TRACE)),
              np.zeros((nb, sched.n_periods, na)))
    dt = 1.0 / cfg.plant_rate
    tick_dt = sched.ntick * dt
    dbc = (np.array([s.dead_band_us for s in nominal.servos], dtype=float)
           if cfg.dead_band_compensation else np.zeros(0))
    pwm_min = np.array([r.motor.pwm_min for r in nominal.rotors]
                       + [s.pwm_min for s in nominal.servos], dtype=float)
    pwm_max = np.array([r.motor.pwm_max for r in nominal.rotors]
                       + [s.pwm_max for s in nominal.servos], dtype=float)
    run = (sched.ntick, dt, tick_dt, sched.n_alt * tick_dt, sched.n_rec,
           _EST_CODE[cfg.estimator], _TC_CODE[cfg.tilt_compensation], sched.depth, nm,
           pwm_min, pwm_max, dbc)
    tables = (sched.steps, sched.refs, sched.ref_changed, sched.alt_tick, sched.gps_call,
              sched.gps_fix, sched.gps_fixno, sched.kfm_ok)
    with ThreadPoolExecutor(max_workers=_THREADS) as pool:
        for k0 in range(0, sched.n_periods, chunk):
            k1 = min(sched.n_periods, k0 + chunk)
            offs = np.concatenate([[0], np.cumsum(sched.draws[k0:k1])]).astype(np.int64)
            noise = np.empty((nb, int(offs[-1])))
            _draw(pool, rngs, noise)
            bk.advance_batch(state, params, tm, tables, run, noise, offs, gps, k0, k1, traces)
            progress(k1 / sched.n_periods)
    wall = (time.perf_counter() - wall0) / nb
    out = [_metrics(scenario, cfg, sched, traces, i, vehicles[i].name, seeds[i],
                    ctrls[i].source, wall) for i in range(nb)]
    if saturation:
        for i, m in enumerate(out):
            m["saturation_s"] = _saturation(traces[2][i], pwm_min, pwm_max, tick_dt,
                                            nominal.actuator_names)
    if extra is not None:
        for i, m in enumerate(out):
            m.update(extra(_record(sched, cfg, traces, i, nm), i))
    return out


def _record(sched: _Schedule, cfg: SimConfig, traces: tuple, i: int, n_motors: int) -> dict:
    """Sample ``i``'s truth, reference and PWM commands as a recording read back."""
    truth_tr, _, pwm = traces
    dt = 1.0 / cfg.plant_rate
    t_truth = (np.arange(truth_tr.shape[1]) + 1) * sched.n_rec * dt
    t_est = (np.arange(sched.n_periods) + 1) * sched.ntick * dt
    names = ("roll", "pitch", "yaw", "x", "y", "z", "vx", "vy", "vz", "p", "q", "r")
    return {"/truth/state": {"t": t_truth, **{k: truth_tr[i, :, j] for j, k in enumerate(names)}},
            "/reference": {"t": t_est, **{k: sched.refs[:, 6 + j]
                                          for j, k in enumerate(ReferenceGenerator.ORDER)}},
            "/actuators/pwm": {"t": t_est, "motor_us": pwm[i, :, :n_motors],
                               "servo_us": pwm[i, :, n_motors:]}}


def _saturation(pwm: np.ndarray, lo: np.ndarray, hi: np.ndarray, tick_dt: float,
                names: list[str]) -> dict[str, float]:
    """Longest unbroken stretch [s] of every actuator's command at a limit, and the max."""
    at = (pwm <= lo + 0.5) | (pwm >= hi - 0.5)
    out = {}
    for j, name in enumerate(names):
        run = best = 0
        for flag in at[:, j]:
            run = run + 1 if flag else 0
            best = max(best, run)
        out[name] = best * tick_dt
    out["max"] = max(out.values())
    return out


def _metrics(scenario: Scenario, cfg: SimConfig, sched: _Schedule, traces: tuple, i: int,
             name: str, seed: int, source: str, wall: float) -> dict:
    """run_metrics of sample ``i`` from its traces (the channels metrics.json reads)."""
    est_tr = traces[1]
    dt = 1.0 / cfg.plant_rate
    t_est = (np.arange(sched.n_periods) + 1) * sched.ntick * dt
    rec = _record(sched, cfg, traces, i, 0)
    del rec["/actuators/pwm"]
    for c, topic in enumerate(("/estimate/state", "/estimate/thesis", "/estimate/improved",
                               "/estimate/accel_aided")):
        cols = est_tr[i, :, 5 * c:5 * c + 5]
        rec[topic] = {"t": t_est, **{k: cols[:, j]
                                     for j, k in enumerate(("roll", "pitch", "yaw", "z", "vz"))}}
    duration = sched.n_periods * sched.ntick * dt
    info = {"vehicle": name, "seed": seed, "controller": "lqr", "estimator": cfg.estimator,
            "weights": source, "attitude_rate_hz": cfg.attitude_rate,
            "altitude_rate_hz": cfg.altitude_rate, "plant_rate_hz": cfg.plant_rate,
            "real_time_factor": round(duration / wall, 1) if wall > 0 else math.inf,
            "wall_time_s": round(wall, 3)}
    return run_metrics(rec, scenario, info)
