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

__all__ = ["CONTROLLERS", "ESTIMATORS", "ReferenceGenerator", "SimConfig", "SimResult",
           "Simulation", "Sink", "TILT_COMPENSATION"]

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
        #: the companion's lateral law in the loop (``sim run --companion``): it owns the
        #: servos and gives PX4's attitude set-point (tiltquad_px4.companion.in_sim)
        self.companion = getattr(mixer, "companion", None)
        gains = config.cascade
        if mixer is not None and hasattr(mixer, "hover_thrust"):
            gains = dataclasses.replace(gains, hover_thrust=mixer.hover_thrust(self.trim_pwm))
        self.cascade = CascadeController(gains)
        self.cascade_position_mode = not any(st.signal in ("roll", "pitch")
                                             for st in scenario.steps)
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

        loop = _ClosedLoop(self, sink if sink is not None else _discard)
        wall0 = _time.perf_counter()
        interrupted = False
        try:
            while loop.step < loop.n_total:
                loop.period()
                if progress is not None and loop.tick % int(self.config.attitude_rate) == 0:
                    progress(loop.step * loop.dt / self.scenario.duration)
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            self.result = SimResult(self.scenario.name, loop.step * loop.dt,
                                    _time.perf_counter() - wall0, loop.step, interrupted)
        return self.result


def _truth_msg(row: np.ndarray) -> dict:
    """/truth/state of one row of the period's truth (state, then accelerations)."""
    r, p, y = euler_from_quaternion(row[6:10])
    return {"roll": r, "pitch": p, "yaw": y,
            "x": float(row[0]), "y": float(row[1]), "z": float(row[2]),
            "vx": float(row[3]), "vy": float(row[4]), "vz": float(row[5]),
            "p": float(row[10]), "q": float(row[11]), "r": float(row[12])}


def _state_msg(x: np.ndarray) -> dict:
    return {"roll": float(x[6]), "pitch": float(x[7]), "yaw": float(x[8]),
            "x": float(x[9]), "y": float(x[10]), "z": float(x[11]),
            "vx": float(x[3]), "vy": float(x[4]), "vz": float(x[5]),
            "p": float(x[0]), "q": float(x[1]), "r": float(x[2])}


def _discard(channel: str, t: float, message: dict) -> None:
    """The sink of a run nobody records."""


@dataclass(frozen=True)
class _Periods:
    """Plant steps per period of the loops and sensors (``alt``: attitude periods per
    altitude period)."""

    tick: int
    alt: int
    rec: int
    mag: int
    baro: int
    imu: int


@dataclass
class _Samples:
    """The sensors of one attitude period as the estimators see them."""

    rotations: np.ndarray        #: body->NED matrix of every plant step of the period
    accel: np.ndarray            #: mean accelerometer reading, m/s^2
    gyro: np.ndarray             #: mean gyro reading, rad/s
    mag: np.ndarray              #: newest magnetometer reading
    baro_height: float           #: height of the newest barometer reading, m
    new_baro: bool               #: a barometer reading arrived in this period


class _ClosedLoop:
    """The state of one run of a :class:`Simulation` and its attitude period, step by step:
    plant, sensors, estimators, controller state, control, recording (section 2.7)."""

    def __init__(self, sim: Simulation, emit: Sink) -> None:
        self.sim, self.emit = sim, emit
        cfg, sc, s = sim.config, sim.scenario, sim.sensors
        self.cfg, self.plant, self.sensors = cfg, sim.plant, s
        self.dt = sim.plant.dt
        self.n = _Periods(
            tick=_period_steps(cfg.plant_rate, cfg.attitude_rate, "attitude_rate"),
            alt=int(round(cfg.attitude_rate / cfg.altitude_rate)),
            rec=_period_steps(cfg.plant_rate, cfg.record_rate, "record_rate"),
            mag=_period_steps(cfg.plant_rate, s.magnetometer.rate, "magnetometer rate"),
            baro=_period_steps(cfg.plant_rate, s.barometer.rate, "barometer rate"),
            imu=_period_steps(cfg.plant_rate, s.accelerometer.rate, "accelerometer rate"))
        self.tick_dt = self.n.tick * self.dt
        self.g = sim.vehicle.gravity
        sim.plant.reset(position=sc.initial_position, euler=sc.initial_euler,
                        trim=sim.lin.trim)
        self.refgen = ReferenceGenerator(sc)
        self.h0 = -sc.initial_position[2]
        self._make_estimators()
        self._make_control()
        self._align()
        self.truth = np.empty((self.n.tick, 19))
        self.n_total = int(round(sc.duration / self.dt))
        self.step = self.tick = 0
        self.started = False
        self.baro_h = self.h0
        self.mag_last: np.ndarray | None = None
        self.a_ned = np.zeros(3)
        self.w_prev = np.zeros(3)
        self.v_prev = np.array(sim.plant.state[3:5])

    def _make_estimators(self) -> None:
        """Both estimator families, fed the same samples; one feeds the controllers."""
        sim, cfg, s, g, h0 = self.sim, self.cfg, self.sensors, self.g, self.h0
        field_ned = s.magnetometer.field_ned
        self.ekf = ThesisAttitudeEkf(self.tick_dt, g, field_ned, x0=np.zeros(3))
        self.qf = QuaternionAttitudeFilter(g, field_ned)
        grad = self._pressure_gradient(h0)
        self.kf_thesis = ThesisAltitudeKf(self.n.alt * self.tick_dt, grad, z0=h0)
        baro_sigma_m = s.barometer.sigma / grad
        # white noise of per-sample sigma at rate f has the density sigma / sqrt(f)
        accel_density = s.accelerometer.sigma / math.sqrt(s.accelerometer.rate)
        self.kf_acc = AcceleratedAltitudeKf(baro_sigma_m, accel_sigma=accel_density, h0=h0)
        gps_cfg = sim.vehicle.sensors.gps
        # noise and the quantiser (uniform, resolution^2 / 12) of the barometer
        baro_q_m = math.hypot(s.barometer.sigma, s.barometer.resolution / math.sqrt(12)) / grad
        self.kf_model = ModelAidedAltitudeKf(
            g, baro_q_m, accel_density, cfg.altitude_noise, h0=h0,
            gps_sigma=((float(gps_cfg.position_noise[2]), float(gps_cfg.velocity_noise))
                       if cfg.altitude_gps else None), gps_delay=float(gps_cfg.delay))
        # the GPS draws from its own stream, so the other sensors' noise does not depend on it
        self.gps = Gps(gps_cfg, np.random.default_rng((sim.seed, 7)))
        self.n_gps = _period_steps(cfg.plant_rate, self.gps.rate, "GPS rate")
        v = sim.vehicle
        self.thrust_model = ThrustModel(v, cfg.thrust_model_error,
                                        motor_speeds=np.asarray(sim.lin.trim.omega, float),
                                        servo_pwm=sim.trim_pwm[v.n_motors:])

    def _align(self, seconds: float = 1.0) -> None:
        """Pre-flight alignment: both attitude estimators start from the mean of ``seconds``
        of accelerometer and magnetometer samples with the vehicle held still at its initial
        attitude (as PX4 aligns on the ground), through TRIAD."""
        s, g = self.sensors, self.g
        R = self.plant.rotation
        n_a = max(1, int(seconds * s.accelerometer.rate))
        n_m = max(1, int(seconds * s.magnetometer.rate))
        f = np.tile(R.T @ np.array([0.0, 0.0, -g]), (n_a, 1))
        acc = s.accelerometer.sample(f, np.zeros((n_a, 3)), np.zeros((n_a, 3))).mean(axis=0)
        mag = s.magnetometer.sample(np.broadcast_to(R, (n_m, 3, 3))).mean(axis=0)
        self.qf.initialise(acc, mag)
        self.ekf.x = self.qf.euler.copy()

    def _pressure_gradient(self, h: float) -> float:
        """|dp/dh| [Pa/m] of eq. 2.6.6 at height ``h`` above home."""
        b = self.sensors.barometer
        return float(abs(b.ideal(-h - 0.5) - b.ideal(-h + 0.5)))

    def _make_control(self) -> None:
        """The controllers' view: PWM, estimated and reference state, LQR partitions."""
        sim, v = self.sim, self.sim.vehicle
        self.pwm = sim.trim_pwm.copy()
        self.u_alt = np.zeros_like(self.pwm)
        self.u_ff = np.zeros_like(self.pwm)
        self.x_est = np.zeros(12)
        self.x_ref = np.zeros(12)
        self.x_ff = np.zeros(12)
        self.last_ref: list = []
        self.thrust = 0.0            # cascade: the altitude loop's collective
        if sim.lqr is not None:
            self.alt_idx = list(sim.design.altitude.states)
            self.K_alt = sim.design.altitude.K
            self.non_alt = [i for i in range(12) if i not in self.alt_idx]
            self.K_rest = sim.lqr.K[:, self.non_alt]
        self.dbc = None
        if self.cfg.dead_band_compensation:
            self.dbc = DeadBandCompensator(np.array([sv.dead_band_us for sv in v.servos]),
                                           sim.trim_pwm[v.n_motors:])

    # ------------------------------------------------------------------ one period
    def period(self) -> None:
        """One attitude period: plant steps, sensors, estimators, control, recording."""
        self._plant_period()
        t = self.step * self.dt
        samples = self._sense(t)
        w_est, acc_cg = self._lever_arm(samples)
        self._estimate(t, samples, w_est, acc_cg)
        self._controller_state(samples.gyro)
        ref = self.refgen.update(t, self.tick_dt)
        x_ref = self.x_ref
        x_ref[6], x_ref[7], x_ref[8] = ref["roll"], ref["pitch"], ref["yaw"]
        x_ref[9], x_ref[10], x_ref[11] = ref["x"], ref["y"], ref["z"]
        self._control(ref)
        self.tick += 1
        self._record(t, ref)

    def _plant_period(self) -> None:
        """The plant over one attitude period, the truth of every step kept."""
        plant, truth, pwm, n_rec, step = self.plant, self.truth, self.pwm, self.n.rec, self.step
        for k in range(self.n.tick):
            plant.step(pwm, 1)
            truth[k, :13] = plant.state[:13]
            truth[k, 13:19] = plant.step_accelerations
            if (step + k + 1) % n_rec == 0:
                self.emit("/truth/state", (step + k + 1) * self.dt, _truth_msg(truth[k]))
        self.step += self.n.tick

    def _sense(self, t: float) -> _Samples:
        """The period's sensor samples, drawn in one vectorised call per sensor."""
        s, truth, n, step, emit, dt = (self.sensors, self.truth, self.n, self.step, self.emit,
                                       self.dt)
        R = rotation_matrix(truth[:, 6:10])
        sel_imu = np.arange(n.tick)[((np.arange(n.tick) + step - n.tick + 1) % n.imu) == 0]
        acc_ned = truth[sel_imu, 13:16].copy()
        acc_ned[:, 2] -= self.g
        f_body = np.einsum("nji,nj->ni", R[sel_imu], acc_ned)
        acc = s.accelerometer.sample(f_body, truth[sel_imu, 10:13], truth[sel_imu, 16:19])
        gyr = s.gyroscope.sample(truth[sel_imu, 10:13])
        acc_m = acc.mean(axis=0)
        gyr_m = gyr.mean(axis=0)
        ks = np.arange(step - n.tick + 1, step + 1)
        mag_sel = np.nonzero(ks % n.mag == 0)[0]
        if mag_sel.size:
            self.mag_last = s.magnetometer.sample(R[mag_sel])[-1]
            # recorded: the sample the estimators use (the newest of the period)
            emit("/sensors/mag", ks[mag_sel[-1]] * dt, {"field": self.mag_last.tolist()})
        baro_sel = np.nonzero(ks % n.baro == 0)[0]
        new_baro = False
        if baro_sel.size:
            press = np.atleast_1d(s.barometer.sample(truth[baro_sel, 2]))
            self.baro_h = float(s.barometer.altitude(press[-1]))
            new_baro = True
            for j, kk in enumerate(ks[baro_sel]):
                emit("/sensors/baro", kk * dt, {"pressure_pa": float(press[j])})
        emit("/sensors/imu", t, {"accel": acc_m.tolist(), "gyro": gyr_m.tolist()})
        if self.mag_last is None:
            self.mag_last = s.magnetometer.sample(R[-1])
        return _Samples(R, acc_m, gyr_m, self.mag_last, self.baro_h, new_baro)

    def _lever_arm(self, samples: _Samples) -> tuple[np.ndarray, np.ndarray]:
        """Bias-corrected rates and the accelerometer moved to the CG: the lever-arm terms of
        eq. 2.6.2 removed using the gyro."""
        w_est = samples.gyro - self.qf.bias
        alpha = (w_est - self.w_prev) / self.tick_dt if self.started else np.zeros(3)
        self.w_prev = w_est
        r_imu = self.sensors.accelerometer.position
        acc_cg = samples.accel - cross(alpha, r_imu) - cross(w_est, cross(w_est, r_imu))
        self.started = True
        return w_est, acc_cg

    def _estimate(self, t: float, samples: _Samples, w_est: np.ndarray,
                  acc_cg: np.ndarray) -> None:
        """Attitude (both families) and altitude (all three filters) estimation."""
        truth, tick_dt, g = self.truth, self.tick_dt, self.g
        # NED acceleration from the (ideal, section 4.4) horizontal velocity
        self.a_ned[0:2] = (truth[-1, 3:5] - self.v_prev) / tick_dt
        self.v_prev = truth[-1, 3:5].copy()
        self.e_thesis = self.ekf.update(samples.gyro, samples.accel, samples.mag)
        self.e_impr = self.qf.update(samples.gyro, acc_cg, samples.mag, tick_dt, self.a_ned)
        Rq = (samples.rotations[-1] if self.cfg.estimator == "truth"
              else rotation_matrix(self.qf.q))
        # the mean of the period's samples belongs to the attitude half a period ago
        acc_cg = acc_cg - cross(w_est, acc_cg) * (0.5 * tick_dt)
        a_down = float(Rq[2] @ acc_cg + g)
        self.kf_acc.predict(a_down, tick_dt)
        baro_h = samples.baro_height
        if samples.new_baro:
            self.kf_acc.correct(baro_h)
        # model-aided: the commanded PWM of the period through the thrust model
        f_m = self.thrust_model.propagate(self.pwm, tick_dt)
        f_m = f_m - cross(w_est, f_m) * (0.5 * tick_dt)
        self.kf_model.update(-float(Rq[2] @ f_m), tick_dt, g - a_down,
                             baro_h if samples.new_baro else None)
        if self.cfg.altitude_gps and self.step % self.n_gps < self.n.tick:
            fix = self.gps.sample(t, truth[-1, 0:3], truth[-1, 3:6])
            if fix is not None:
                self.kf_model.correct_gps(-float(fix.position_ned[2]),
                                          -float(fix.velocity_ned[2]))
        if self.tick % self.n.alt == 0:
            self.alt_thesis = self.kf_thesis.update(baro_h)

    def _controller_state(self, gyr: np.ndarray) -> None:
        """x_est of the configured estimator (``gyr``: the period's mean gyro); x/y velocity
        and position ideal (section 4.4)."""
        xt, est = self.truth[-1], self.cfg.estimator
        if est == "truth":
            eul, rates = tuple(euler_from_quaternion(xt[6:10])), xt[10:13]
            h_est, vz_up = -xt[2], -xt[5]
        elif est == "thesis":
            eul, rates = self.e_thesis, gyr
            h_est, vz_up = self.alt_thesis[1], self.alt_thesis[0]
        elif est == "accel-aided":
            eul, rates = self.e_impr, gyr - self.qf.bias
            h_est, vz_up = self.kf_acc.height, self.kf_acc.climb_rate
        else:
            eul, rates = self.e_impr, gyr - self.qf.bias
            h_est, vz_up = self.kf_model.height, self.kf_model.climb_rate
        x_est = self.x_est
        x_est[0:3] = rates
        x_est[3:5] = xt[3:5]
        x_est[5] = -vz_up
        x_est[6:9] = eul
        x_est[9:11] = xt[0:2]
        x_est[11] = -h_est

    def _control(self, ref: dict) -> None:
        """The configured controller's PWM for the coming period."""
        sim, cfg = self.sim, self.cfg
        alt_tick = self.tick % self.n.alt == 0
        if cfg.controller != "lqr":
            pwm = self._cascade_step(ref, alt_tick)
            if self.dbc is not None:         # the same servo output stage as the LQR's
                pwm[sim.vehicle.n_motors:] = self.dbc(pwm[sim.vehicle.n_motors:])
            self.pwm = pwm
            return
        e = self.x_est - self.x_ref
        e[8] = (e[8] + math.pi) % (2 * math.pi) - math.pi
        if alt_tick:
            self.u_alt = -(self.K_alt @ e[self.alt_idx])
        if cfg.tilt_compensation == "estimate":
            self.x_ff[6:8] = self.x_est[6:8]
            self.u_ff = sim.lqr.feedforward(self.x_ff)
        elif cfg.tilt_compensation == "reference" and self._ref_changed(ref):
            self.u_ff = sim.lqr.feedforward(self.x_ref)
        pwm = np.clip(sim.trim_pwm + self.u_ff - self.K_rest @ e[self.non_alt] + self.u_alt,
                      sim.pwm_min, sim.pwm_max)
        if self.dbc is not None:
            n_motors = sim.vehicle.n_motors
            pwm[n_motors:] = self.dbc(pwm[n_motors:])
        self.pwm = pwm

    def _cascade_step(self, ref: dict, alt_tick: bool) -> np.ndarray:
        """PWM from the PX4-style cascade through the mixer; the thrust is updated at the
        altitude rate."""
        sim, x_est = self.sim, self.x_est
        c = sim.cascade
        q = quaternion_from_euler(*x_est[6:9])
        q_sp = quaternion_from_euler(ref["roll"], ref["pitch"], ref["yaw"])
        servo_pwm = None
        if sim.companion is not None:
            q_sp, self.thrust, servo_pwm = sim.companion(self.step * self.dt, x_est, ref,
                                                         self.tick_dt)
        elif sim.cascade_position_mode:   # PX4 position mode; attitude steps fly altitude mode
            q_sp, self.thrust = c.position(x_est[9:12], x_est[3:6], (ref["x"], ref["y"],
                                           ref["z"]), ref["yaw"], sim.vehicle.gravity,
                                           self.tick_dt)
        rates_sp = c.attitude(q, q_sp)
        torque = c.rates(x_est[0:3], rates_sp, self.tick_dt)
        if alt_tick and not sim.cascade_position_mode and servo_pwm is None:
            tilt = math.cos(x_est[6]) * math.cos(x_est[7])
            self.thrust = c.thrust(x_est[11], x_est[5], ref["z"], tilt,
                                   self.n.alt * self.tick_dt)
        cmd = np.array([torque[0], torque[1], torque[2], self.thrust])
        pwm = np.asarray(sim.mixer(cmd), dtype=float)
        if servo_pwm is not None:
            pwm[sim.vehicle.n_motors:] = servo_pwm
        return np.clip(pwm, sim.pwm_min, sim.pwm_max)

    def _ref_changed(self, ref: dict) -> bool:
        vals = [ref[k] for k in ReferenceGenerator.ORDER]
        if vals != self.last_ref:
            self.last_ref[:] = vals
            return True
        return False

    def _record(self, t: float, ref: dict) -> None:
        """The period's estimates, reference and actuator commands to the sink."""
        emit, e_thesis, e_impr, alt = self.emit, self.e_thesis, self.e_impr, self.alt_thesis
        kf_model, kf_acc, bias = self.kf_model, self.kf_acc, self.qf.bias.tolist()
        emit("/estimate/state", t, _state_msg(self.x_est))
        emit("/estimate/thesis", t, {
            "roll": float(e_thesis[0]), "pitch": float(e_thesis[1]),
            "yaw": float(e_thesis[2]), "z": float(-alt[1]), "vz": float(-alt[0])})
        emit("/estimate/improved", t, {
            "roll": float(e_impr[0]), "pitch": float(e_impr[1]),
            "yaw": float(e_impr[2]), "z": float(-kf_model.height),
            "vz": float(-kf_model.climb_rate), "gyro_bias": bias,
            "thrust_scale_error": kf_model.thrust_scale_error})
        emit("/estimate/accel_aided", t, {
            "roll": float(e_impr[0]), "pitch": float(e_impr[1]),
            "yaw": float(e_impr[2]), "z": float(-kf_acc.height),
            "vz": float(-kf_acc.climb_rate), "gyro_bias": bias})
        emit("/reference", t, {k: float(ref[k]) for k in ReferenceGenerator.ORDER})
        n_motors = self.sim.vehicle.n_motors
        emit("/actuators/pwm", t, {"motor_us": self.pwm[:n_motors].tolist(),
                                   "servo_us": self.pwm[n_motors:].tolist()})
