"""Fixed-step closed-loop simulator (thesis section 2.7): plant, sensors, estimators, controllers.

The plant (numba, RK4) runs at ``plant_rate`` (1 kHz default) with the actuators' saturation,
dead band, integer PWM, lag and rate limits.  The sensors sample at their own rates (vehicle
file), the attitude loop (estimator + attitude and position controllers) at ``attitude_rate``
(thesis: 40 Hz) and the altitude loop at ``altitude_rate`` (thesis: 20 Hz, with the barometer).
Every rate must divide the plant rate, and the altitude rate must divide the attitude rate.

Per attitude period the plant is stepped one plant step at a time, the truth of every step is
kept, and the sensors draw their samples of the period in one vectorised call; the estimators see
the mean gyro and accelerometer of the period (a decimating low-pass, as the thesis' filtered
gyro, section 4.4) and the newest magnetometer and barometer samples.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.gnc.control import (
    TUNED,
    CascadeController,
    CascadeGains,
    DeadBandCompensator,
    LqrController,
    LqrWeights,
    design_lqr,
)
from tiltquad_px4.gnc.estimation import (
    AcceleratedAltitudeKf,
    QuaternionAttitudeFilter,
    ThesisAltitudeKf,
    ThesisAttitudeEkf,
)
from tiltquad_px4.gnc.model_aided import ModelAidedAltitudeKf, ModelAidedNoise, ThrustModel
from tiltquad_px4.model.dynamics import Plant
from tiltquad_px4.model.linear import linearize
from tiltquad_px4.model.rotations import (
    cross,
    euler_from_quaternion,
    quaternion_from_euler,
    rotation_matrix,
)
from tiltquad_px4.model.sensors import Gps, SensorSuite
from tiltquad_px4.sim.scenarios import Scenario

CONTROLLERS = ("lqr", "cascade")
#: in the loop: improved (quaternion filter + model-aided altitude KF), accel-aided (quaternion
#: filter + the accelerometer-aided altitude KF), thesis (Algorithm 1 + eqs. 4.4.15-4.4.17), truth
ESTIMATORS = ("improved", "accel-aided", "thesis", "truth")
#: rotor counter-tilt that keeps the thrust vertical: from the estimated attitude, from the
#: attitude reference, or none (the thesis: position LQR only)
TILT_COMPENSATION = ("estimate", "reference", "off")

#: Sink for recorded messages: (channel, time [s], message dict)
Sink = Callable[[str, float, dict], None]


@dataclass(frozen=True)
class SimConfig:
    """Rates [Hz], controller and estimator choice of one run."""

    plant_rate: float = 1000.0
    attitude_rate: float = 40.0
    altitude_rate: float = 20.0
    record_rate: float = 100.0
    controller: str = "lqr"
    estimator: str = "improved"
    weights: LqrWeights = TUNED
    cascade: CascadeGains = field(default_factory=CascadeGains)
    home_altitude: float = 0.0
    dead_band_compensation: bool = True
    tilt_compensation: str = "estimate"
    #: the model-aided altitude KF: its noise, GPS height/climb-rate fusion, and the relative
    #: error of its thrust model (robustness studies; 0 = the vehicle file's K_T)
    altitude_noise: ModelAidedNoise = field(default_factory=ModelAidedNoise)
    altitude_gps: bool = True
    thrust_model_error: float = 0.0

    def check(self) -> None:
        """Raise UserError for rates that do not divide or unknown choices."""
        if self.controller not in CONTROLLERS:
            raise UserError(f"controller: {self.controller!r} is not one of "
                            f"{', '.join(CONTROLLERS)}")
        if self.estimator not in ESTIMATORS:
            raise UserError(f"estimator: {self.estimator!r} is not one of "
                            f"{', '.join(ESTIMATORS)}")
        for name in ("attitude_rate", "altitude_rate", "record_rate"):
            r = getattr(self, name)
            if r <= 0 or abs(self.plant_rate / r - round(self.plant_rate / r)) > 1e-9:
                raise UserError(f"{name}: {r:g} Hz does not divide the plant rate "
                                f"{self.plant_rate:g} Hz")
        if self.tilt_compensation not in TILT_COMPENSATION:
            raise UserError(f"tilt_compensation: {self.tilt_compensation!r} is not one of "
                            f"{', '.join(TILT_COMPENSATION)}")
        if not -0.9 < self.thrust_model_error < 10.0:
            raise UserError(f"thrust_model_error: {self.thrust_model_error:g} is outside "
                            "(-0.9, 10)")
        ratio = self.attitude_rate / self.altitude_rate
        if abs(ratio - round(ratio)) > 1e-9:
            raise UserError(f"altitude_rate: {self.altitude_rate:g} Hz does not divide the "
                            f"attitude rate {self.attitude_rate:g} Hz")


def _period_steps(plant_rate: float, rate: float, what: str) -> int:
    n = plant_rate / rate
    if rate <= 0 or abs(n - round(n)) > 1e-9:
        raise UserError(f"{what}: {rate:g} Hz does not divide the plant rate {plant_rate:g} Hz")
    return int(round(n))


class ReferenceGenerator:
    """Piecewise-constant references of a scenario, optionally rate limited per signal."""

    ORDER = ("roll", "pitch", "yaw", "x", "y", "z")

    def __init__(self, scenario: Scenario) -> None:
        self.target = scenario.initial_reference()
        self.value = dict(self.target)
        self.steps = list(scenario.steps)
        self.limits = scenario.rate_limits
        self._i = 0

    def update(self, t: float, dt: float) -> dict[str, float]:
        """References at time ``t`` after a period ``dt``."""
        while self._i < len(self.steps) and self.steps[self._i].time <= t + 1e-9:
            s = self.steps[self._i]
            self.target[s.signal] = s.value
            self._i += 1
        for k, tgt in self.target.items():
            lim = self.limits.get(k)
            if lim is None:
                self.value[k] = tgt
            else:
                d = tgt - self.value[k]
                self.value[k] += max(-lim * dt, min(lim * dt, d))
        return self.value


@dataclass
class SimResult:
    """What a run produced besides its recording: wall time and step count."""

    scenario: str
    duration: float
    wall_time_s: float
    plant_steps: int
    interrupted: bool = False

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.duration / self.wall_time_s if self.wall_time_s > 0 else math.inf


class Simulation:
    """One closed loop for one vehicle and scenario; ``run`` streams messages to a sink.

    Parameters
    ----------
    vehicle : Vehicle
    scenario : Scenario
    config : SimConfig
    seed : int
        Seeds the sensor noise (numpy Generator; no global random state).
    mixer : callable, optional
        For the cascade controller: maps normalised (roll, pitch, yaw, thrust) to the
        actuator PWM (n_actuators,) us, e.g. a generated PX4 mixer file's evaluator.
    """

    def __init__(self, vehicle, scenario: Scenario, config: SimConfig = SimConfig(),
                 seed: int = 0, mixer: Callable[[np.ndarray], np.ndarray] | None = None,
                 linear_model=None) -> None:
        config.check()
        self.vehicle = vehicle
        self.scenario = scenario
        self.config = config
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.lin = linear_model if linear_model is not None else linearize(vehicle)
        self.trim_pwm = np.asarray(self.lin.trim.pwm, dtype=float)
        v = vehicle
        self.pwm_min = np.array([r.motor.pwm_min for r in v.rotors]
                                + [s.pwm_min for s in v.servos], dtype=float)
        self.pwm_max = np.array([r.motor.pwm_max for r in v.rotors]
                                + [s.pwm_max for s in v.servos], dtype=float)
        self.design = self.lqr = None
        if config.controller == "lqr":
            try:
                self.design = design_lqr(self.lin.A, self.lin.B, config.weights)
            except UserError as exc:
                raise UserError(f"vehicle {vehicle.name}: {exc}") from None
            self.lqr = LqrController(self.design, self.trim_pwm, self.pwm_min, self.pwm_max)
        if config.controller == "cascade" and mixer is None:
            raise UserError("controller: 'cascade' needs a mixer (normalised commands -> PWM)")
        self.mixer = mixer
        gains = config.cascade
        if mixer is not None and hasattr(mixer, "hover_thrust"):
            gains = dataclasses.replace(gains, hover_thrust=mixer.hover_thrust(self.trim_pwm))
        self.cascade = CascadeController(gains)
        self.sensors = SensorSuite.from_vehicle(v, self.rng, home_altitude=config.home_altitude)
        self.plant = Plant(v, dt=1.0 / config.plant_rate)

    # ------------------------------------------------------------------ main loop
    def run(self, sink: Sink | None = None, progress: Callable[[float], None] | None = None
            ) -> SimResult:
        """Run the scenario; messages go to ``sink`` as they are produced.

        A KeyboardInterrupt stops the loop after the current period and is re-raised, so the
        caller can close its recording; everything up to then has been sent to the sink.
        """
        import time as _time

        cfg, sc, v = self.config, self.scenario, self.vehicle
        emit = sink if sink is not None else (lambda ch, t, m: None)
        plant = self.plant
        dt = plant.dt
        n_tick = _period_steps(cfg.plant_rate, cfg.attitude_rate, "attitude_rate")
        n_alt = int(round(cfg.attitude_rate / cfg.altitude_rate))
        n_rec = _period_steps(cfg.plant_rate, cfg.record_rate, "record_rate")
        s = self.sensors
        n_mag = _period_steps(cfg.plant_rate, s.magnetometer.rate, "magnetometer rate")
        n_baro = _period_steps(cfg.plant_rate, s.barometer.rate, "barometer rate")
        n_imu = _period_steps(cfg.plant_rate, s.accelerometer.rate, "accelerometer rate")
        g = v.gravity
        tick_dt = n_tick * dt

        plant.reset(position=sc.initial_position, euler=sc.initial_euler, trim=self.lin.trim)
        refgen = ReferenceGenerator(sc)
        field_ned = s.magnetometer.field_ned
        # estimators: both families run on the same samples; one feeds the controllers
        ekf = ThesisAttitudeEkf(tick_dt, g, field_ned, x0=np.zeros(3))
        qf = QuaternionAttitudeFilter(g, field_ned)
        h0 = -sc.initial_position[2]
        grad = self._pressure_gradient(h0)
        kf_thesis = ThesisAltitudeKf(n_alt * tick_dt, grad, z0=h0)
        baro_sigma_m = s.barometer.sigma / grad
        # white noise of per-sample sigma at rate f has the density sigma / sqrt(f)
        accel_density = s.accelerometer.sigma / math.sqrt(s.accelerometer.rate)
        kf_acc = AcceleratedAltitudeKf(baro_sigma_m, accel_sigma=accel_density, h0=h0)
        gps_cfg = v.sensors.gps
        # noise and the quantiser (uniform, resolution^2 / 12) of the barometer
        baro_q_m = math.hypot(s.barometer.sigma, s.barometer.resolution / math.sqrt(12)) / grad
        kf_model = ModelAidedAltitudeKf(
            g, baro_q_m, accel_density, cfg.altitude_noise, h0=h0,
            gps_sigma=((float(gps_cfg.position_noise[2]), float(gps_cfg.velocity_noise))
                       if cfg.altitude_gps else None), gps_delay=float(gps_cfg.delay))
        # the GPS draws from its own stream, so the other sensors' noise does not depend on it
        gps = Gps(gps_cfg, np.random.default_rng((self.seed, 7)))
        n_gps = _period_steps(cfg.plant_rate, gps.rate, "GPS rate")
        thrust_model = ThrustModel(v, cfg.thrust_model_error,
                                   motor_speeds=np.asarray(self.lin.trim.omega, float),
                                   servo_pwm=self.trim_pwm[v.n_motors:])
        # the controllers' view
        pwm = self.trim_pwm.copy()
        u_alt = np.zeros_like(pwm)
        x_est = np.zeros(12)
        x_ref = np.zeros(12)
        if self.lqr is not None:
            alt_idx = list(self.design.altitude.states)
            K_alt = self.design.altitude.K
            non_alt = [i for i in range(12) if i not in alt_idx]
            K_rest = self.lqr.K[:, non_alt]

        self._align(qf, ekf)
        truth = np.empty((n_tick, 19))
        dbc = None
        if cfg.dead_band_compensation:
            dbc = DeadBandCompensator(np.array([sv.dead_band_us for sv in v.servos]),
                                      self.trim_pwm[v.n_motors:])
        u_ff = np.zeros_like(pwm)
        x_ff = np.zeros(12)
        last_ref: list = []

        def ref_changed(r: dict) -> bool:
            vals = [r[k] for k in ReferenceGenerator.ORDER]
            if vals != last_ref:
                last_ref[:] = vals
                return True
            return False

        n_total = int(round(sc.duration / dt))
        step = 0
        tick = 0
        started = False
        wall0 = _time.perf_counter()
        interrupted = False
        baro_h = h0
        mag_last = None
        a_ned = np.zeros(3)
        r_imu = s.accelerometer.position
        w_prev = np.zeros(3)
        v_prev = np.array(plant.state[3:5])
        try:
            while step < n_total:
                # ---- plant over one attitude period, truth kept per step
                for k in range(n_tick):
                    plant.step(pwm, 1)
                    truth[k, :13] = plant.state[:13]
                    truth[k, 13:19] = plant.step_accelerations
                    if (step + k + 1) % n_rec == 0:
                        self._emit_truth(emit, (step + k + 1) * dt, truth[k])
                step += n_tick
                t = step * dt
                # ---- sensors: vectorised over the period
                q = truth[:, 6:10]
                R = rotation_matrix(q)
                sel_imu = np.arange(n_tick)[((np.arange(n_tick) + step - n_tick + 1) % n_imu) == 0]
                Ri = R[sel_imu]
                acc_ned = truth[sel_imu, 13:16].copy()
                acc_ned[:, 2] -= g
                f_body = np.einsum("nji,nj->ni", Ri, acc_ned)
                acc = s.accelerometer.sample(f_body, truth[sel_imu, 10:13],
                                             truth[sel_imu, 16:19])
                gyr = s.gyroscope.sample(truth[sel_imu, 10:13])
                acc_m = acc.mean(axis=0)
                gyr_m = gyr.mean(axis=0)
                ks = np.arange(step - n_tick + 1, step + 1)
                mag_sel = np.nonzero(ks % n_mag == 0)[0]
                if mag_sel.size:
                    mags = s.magnetometer.sample(R[mag_sel])
                    mag_last = mags[-1]
                    # recorded: the sample the estimators use (the newest of the period)
                    emit("/sensors/mag", ks[mag_sel[-1]] * dt, {"field": mag_last.tolist()})
                baro_sel = np.nonzero(ks % n_baro == 0)[0]
                new_baro = False
                if baro_sel.size:
                    press = s.barometer.sample(truth[baro_sel, 2])
                    press = np.atleast_1d(press)
                    baro_h = float(s.barometer.altitude(press[-1]))
                    new_baro = True
                    for j, kk in enumerate(ks[baro_sel]):
                        emit("/sensors/baro", kk * dt, {"pressure_pa": float(press[j])})
                emit("/sensors/imu", t, {"accel": acc_m.tolist(), "gyro": gyr_m.tolist()})
                if mag_last is None:
                    mag_last = s.magnetometer.sample(R[-1])
                # NED acceleration from the (ideal, section 4.4) horizontal velocity
                a_ned[0:2] = (truth[-1, 3:5] - v_prev) / tick_dt
                v_prev = truth[-1, 3:5].copy()
                # accelerometer at the CG: remove the lever-arm terms of eq. 2.6.2 using the gyro
                w_est = gyr_m - qf.bias
                alpha = (w_est - w_prev) / tick_dt if started else np.zeros(3)
                w_prev = w_est
                acc_cg = acc_m - cross(alpha, r_imu) - cross(w_est, cross(w_est, r_imu))
                started = True
                # ---- attitude estimation (both), altitude estimation (both)
                e_thesis = ekf.update(gyr_m, acc_m, mag_last)
                e_impr = qf.update(gyr_m, acc_cg, mag_last, tick_dt, a_ned)
                Rq = R[-1] if cfg.estimator == "truth" else rotation_matrix(qf.q)
                # the mean of the period's samples belongs to the attitude half a period ago
                acc_cg = acc_cg - cross(w_est, acc_cg) * (0.5 * tick_dt)
                a_down = float(Rq[2] @ acc_cg + g)
                kf_acc.predict(a_down, tick_dt)
                if new_baro:
                    kf_acc.correct(baro_h)
                # model-aided: the commanded PWM of the period through the thrust model
                f_m = thrust_model.propagate(pwm, tick_dt)
                f_m = f_m - cross(w_est, f_m) * (0.5 * tick_dt)
                kf_model.update(-float(Rq[2] @ f_m), tick_dt, g - a_down,
                                baro_h if new_baro else None)
                if cfg.altitude_gps and step % n_gps < n_tick:
                    fix = gps.sample(t, truth[-1, 0:3], truth[-1, 3:6])
                    if fix is not None:
                        kf_model.correct_gps(-float(fix.position_ned[2]),
                                             -float(fix.velocity_ned[2]))
                if tick % n_alt == 0:
                    alt_thesis = kf_thesis.update(baro_h)
                # ---- state for the controllers
                xt = truth[-1]
                eul_true = tuple(euler_from_quaternion(xt[6:10]))
                if cfg.estimator == "truth":
                    eul, rates = eul_true, xt[10:13]
                    h_est, vz_up = -xt[2], -xt[5]
                elif cfg.estimator == "thesis":
                    eul, rates = e_thesis, gyr_m
                    h_est, vz_up = alt_thesis[1], alt_thesis[0]
                elif cfg.estimator == "accel-aided":
                    eul, rates = e_impr, gyr_m - qf.bias
                    h_est, vz_up = kf_acc.height, kf_acc.climb_rate
                else:
                    eul, rates = e_impr, gyr_m - qf.bias
                    h_est, vz_up = kf_model.height, kf_model.climb_rate
                x_est[0:3] = rates
                x_est[3:5] = xt[3:5]           # x/y velocity and position: ideal (section 4.4)
                x_est[5] = -vz_up
                x_est[6:9] = eul
                x_est[9:11] = xt[0:2]
                x_est[11] = -h_est
                ref = refgen.update(t, tick_dt)
                x_ref[6], x_ref[7], x_ref[8] = ref["roll"], ref["pitch"], ref["yaw"]
                x_ref[9], x_ref[10], x_ref[11] = ref["x"], ref["y"], ref["z"]
                # ---- control
                if cfg.controller == "lqr":
                    e = x_est - x_ref
                    e[8] = (e[8] + math.pi) % (2 * math.pi) - math.pi
                    if tick % n_alt == 0:
                        u_alt = -(K_alt @ e[alt_idx])
                    if cfg.tilt_compensation == "estimate":
                        x_ff[6:8] = x_est[6:8]
                        u_ff = self.lqr.feedforward(x_ff)
                    elif cfg.tilt_compensation == "reference" and ref_changed(ref):
                        u_ff = self.lqr.feedforward(x_ref)
                    pwm = np.clip(self.trim_pwm + u_ff - K_rest @ e[non_alt] + u_alt,
                                  self.pwm_min, self.pwm_max)
                    if dbc is not None:
                        pwm[v.n_motors:] = dbc(pwm[v.n_motors:])
                else:
                    pwm = self._cascade_step(x_est, ref, tick_dt, tick % n_alt == 0,
                                             n_alt * tick_dt)
                tick += 1
                emit("/estimate/state", t, _state_msg(x_est))
                emit("/estimate/thesis", t, {
                    "roll": float(e_thesis[0]), "pitch": float(e_thesis[1]),
                    "yaw": float(e_thesis[2]), "z": float(-alt_thesis[1]),
                    "vz": float(-alt_thesis[0])})
                emit("/estimate/improved", t, {
                    "roll": float(e_impr[0]), "pitch": float(e_impr[1]),
                    "yaw": float(e_impr[2]), "z": float(-kf_model.height),
                    "vz": float(-kf_model.climb_rate), "gyro_bias": qf.bias.tolist(),
                    "thrust_scale_error": kf_model.thrust_scale_error})
                emit("/estimate/accel_aided", t, {
                    "roll": float(e_impr[0]), "pitch": float(e_impr[1]),
                    "yaw": float(e_impr[2]), "z": float(-kf_acc.height),
                    "vz": float(-kf_acc.climb_rate), "gyro_bias": qf.bias.tolist()})
                emit("/reference", t, {k: float(ref[k]) for k in ReferenceGenerator.ORDER})
                emit("/actuators/pwm", t, {"motor_us": pwm[:v.n_motors].tolist(),
                                           "servo_us": pwm[v.n_motors:].tolist()})
                if progress is not None and tick % int(cfg.attitude_rate) == 0:
                    progress(t / sc.duration)
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            self.result = SimResult(sc.name, step * dt, _time.perf_counter() - wall0, step,
                                    interrupted)
        return self.result

    def _align(self, qf: QuaternionAttitudeFilter, ekf: ThesisAttitudeEkf,
               seconds: float = 1.0) -> None:
        """Pre-flight alignment: both attitude estimators start from the mean of ``seconds``
        of accelerometer and magnetometer samples with the vehicle held still at its initial
        attitude (as PX4 aligns on the ground), through TRIAD."""
        s, g = self.sensors, self.vehicle.gravity
        R = self.plant.rotation
        n_a = max(1, int(seconds * s.accelerometer.rate))
        n_m = max(1, int(seconds * s.magnetometer.rate))
        f = np.tile(R.T @ np.array([0.0, 0.0, -g]), (n_a, 1))
        acc = s.accelerometer.sample(f, np.zeros((n_a, 3)), np.zeros((n_a, 3))).mean(axis=0)
        mag = s.magnetometer.sample(np.broadcast_to(R, (n_m, 3, 3))).mean(axis=0)
        qf.initialise(acc, mag)
        ekf.x = qf.euler.copy()

    def _pressure_gradient(self, h: float) -> float:
        """|dp/dh| [Pa/m] of eq. 2.6.6 at height ``h`` above home."""
        b = self.sensors.barometer
        return float(abs(b.ideal(-h - 0.5) - b.ideal(-h + 0.5)))

    def _cascade_step(self, x_est: np.ndarray, ref: dict, dt: float, alt_tick: bool,
                      alt_dt: float) -> np.ndarray:
        c = self.cascade
        q = quaternion_from_euler(*x_est[6:9])
        q_sp = quaternion_from_euler(ref["roll"], ref["pitch"], ref["yaw"])
        rates_sp = c.attitude(q, q_sp)
        torque = c.rates(x_est[0:3], rates_sp, dt)
        if alt_tick or not hasattr(self, "_thrust"):
            tilt = math.cos(x_est[6]) * math.cos(x_est[7])
            self._thrust = c.thrust(x_est[11], x_est[5], ref["z"], tilt, alt_dt)
        cmd = np.array([torque[0], torque[1], torque[2], self._thrust])
        return np.clip(np.asarray(self.mixer(cmd), dtype=float), self.pwm_min, self.pwm_max)

    def _emit_truth(self, emit: Sink, t: float, row: np.ndarray) -> None:
        r, p, y = euler_from_quaternion(row[6:10])
        emit("/truth/state", t, {
            "roll": r, "pitch": p, "yaw": y,
            "x": float(row[0]), "y": float(row[1]), "z": float(row[2]),
            "vx": float(row[3]), "vy": float(row[4]), "vz": float(row[5]),
            "p": float(row[10]), "q": float(row[11]), "r": float(row[12])})


def _state_msg(x: np.ndarray) -> dict:
    return {"roll": float(x[6]), "pitch": float(x[7]), "yaw": float(x[8]),
            "x": float(x[9]), "y": float(x[10]), "z": float(x[11]),
            "vx": float(x[3]), "vy": float(x[4]), "vz": float(x[5]),
            "p": float(x[0]), "q": float(x[1]), "r": float(x[2])}
