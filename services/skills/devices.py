"""Device skills with feedback, on sim time: stir, heat or chill, dispense, clean.

Each waits for the device to reach its setpoint before it counts the requested time, and gives
up after a bounded time with a typed Error rather than going on early.
"""

from __future__ import annotations

from dataclasses import dataclass

from models import load_reagents
from services.skills.ports import Clock, Devices, Sensors, fail


@dataclass(frozen=True)
class DeviceConfig:
    """Times in sim s.

    rpm_tol: stirring counts once within this of the setpoint (rpm), and fails beyond three times
    it; spinup_timeout_s: how long the stirrer may take to get there; temp_tol_c: the band the
    filtered temperature must reach and stay in (°C; leaving twice it fails the hold);
    heat_rate_c_s: the slowest heating the timeout allows for (°C/s); heat_margin_s: added to that
    time; poll_s: how often the stir and heat loops look; dispense_rate_g_s: the pump's slowest
    expected flow (g/s); dispense_margin_s: added to the time that flow needs for the target;
    dispense_stop_early_g: the pump stops once the predicted reading is this close to the target
    (g); scale_lag_s: the balance's own lag before the filter (latency, settling, averaging: the
    sim scale's 0.05 s latency, 0.1 s settling and half its 0.5 s average), added to the filter's
    published delay to predict the reading; dispense_poll_s: how often the dispense loop looks,
    finer than poll_s since the pump's stop is timed on it."""

    rpm_tol: float = 15.0
    spinup_timeout_s: float = 30.0
    temp_tol_c: float = 1.0
    heat_rate_c_s: float = 0.05
    heat_margin_s: float = 120.0
    poll_s: float = 0.1
    dispense_rate_g_s: float = 0.5
    dispense_margin_s: float = 30.0
    dispense_stop_early_g: float = 0.02
    scale_lag_s: float = 0.40
    dispense_poll_s: float = 0.02


def _wait_until(clock: Clock, deadline_s: float, poll_s: float, done: object) -> bool:
    while clock.now_s() < deadline_s:
        if callable(done) and done():
            return True
        clock.sleep_s(poll_s)
    return bool(callable(done) and done())


def stir(devices: Devices, clock: Clock, vessel: str, rpm: float, time_s: float,
         cfg: DeviceConfig = DeviceConfig()) -> float:
    """Spin up, check the stir bar is in ``vessel`` on the plate, stir ``time_s``; returns the mean rpm."""
    devices.hotplate(None, rpm)
    start = clock.now_s()

    def at_speed() -> bool:
        st = devices.hotplate_state()
        return abs(st.stirrer_rpm - rpm) <= cfg.rpm_tol

    if not _wait_until(clock, start + cfg.spinup_timeout_s, cfg.poll_s, at_speed):
        devices.hotplate(None, 0.0)
        raise fail("timeout", f"the stirrer did not reach {rpm:g} rpm within {cfg.spinup_timeout_s:g} s",
                   object_id=vessel)
    st = devices.hotplate_state()
    if st.vessel_on_plate != vessel or not st.stirring:
        devices.hotplate(None, 0.0)
        why = (f"{st.vessel_on_plate} is on the plate" if st.vessel_on_plate and st.vessel_on_plate != vessel
               else "no vessel is on the plate" if not st.vessel_on_plate else "the stir bar is not in it")
        raise fail("execution_failed", f"cannot stir {vessel}: {why}", object_id=vessel)
    t0, samples = clock.now_s(), []
    while clock.now_s() - t0 < time_s:
        st = devices.hotplate_state()
        if abs(st.stirrer_rpm - rpm) > 3 * cfg.rpm_tol or not st.stirring:
            devices.hotplate(None, 0.0)
            raise fail("execution_failed", f"stirring {vessel} stopped after {clock.now_s() - t0:.1f} s "
                       f"({st.stirrer_rpm:.0f} rpm)", object_id=vessel)
        samples.append(st.stirrer_rpm)
        clock.sleep_s(min(cfg.poll_s, max(time_s - (clock.now_s() - t0), 0.0)) or cfg.poll_s)
    devices.hotplate(None, 0.0)
    return sum(samples) / len(samples) if samples else rpm


def heat(devices: Devices, sensors: Sensors, clock: Clock, vessel: str, temp_c: float, time_s: float,
         cfg: DeviceConfig = DeviceConfig()) -> float:
    """Bring the contents to ``temp_c`` (filtered reading within ``temp_tol_c``), hold ``time_s``
    inside the band, switch off; returns the mean temperature held."""
    devices.hotplate(temp_c, 0.0)
    start_c = sensors.temperature().temp_c
    budget = abs(temp_c - start_c) / cfg.heat_rate_c_s + cfg.heat_margin_s
    deadline = clock.now_s() + budget
    if not _wait_until(clock, deadline, cfg.poll_s, lambda: abs(sensors.temperature().temp_c - temp_c)
                       <= cfg.temp_tol_c):
        devices.hotplate(None, 0.0)
        raise fail("timeout", f"{vessel} did not reach {temp_c:g} °C within {budget:.0f} s "
                   f"(at {sensors.temperature().temp_c:.1f} °C)", object_id=vessel)
    t0, samples = clock.now_s(), []
    while clock.now_s() - t0 < time_s:
        t = sensors.temperature().temp_c
        if abs(t - temp_c) > 2 * cfg.temp_tol_c:
            devices.hotplate(None, 0.0)
            raise fail("execution_failed", f"{vessel} left the band: {t:.1f} °C while holding {temp_c:g} °C",
                       object_id=vessel)
        samples.append(t)
        clock.sleep_s(cfg.poll_s)
    devices.hotplate(None, 0.0)
    return sum(samples) / len(samples) if samples else temp_c


def dispense(devices: Devices, sensors: Sensors, clock: Clock, vessel: str, reagent: str, volume_ml: float,
             cfg: DeviceConfig = DeviceConfig()) -> float:
    """Add: run the pump into ``vessel`` on the scale until the scale shows the reagent's mass;
    returns the mass added (g)."""
    target_g = volume_ml * load_reagents().get(reagent).density_g_ml
    first = sensors.scale()
    m0 = first.mass_g
    horizon = cfg.scale_lag_s + first.delay_s
    history: list[tuple[float, float]] = []

    def predicted_full() -> bool:
        # like the pour: what is still in the sensor chain will show up; stop when it reaches the target
        r = sensors.scale()
        history.append((clock.now_s(), r.mass_g - m0))
        del history[:-4]
        (t0, a), (t1, b) = history[0], history[-1]
        rate = (b - a) / (t1 - t0) if t1 > t0 else 0.0
        return b + max(rate, 0.0) * horizon >= target_g - cfg.dispense_stop_early_g

    devices.dispense(vessel, reagent, volume_ml)
    deadline = clock.now_s() + target_g / cfg.dispense_rate_g_s + cfg.dispense_margin_s
    reached = _wait_until(clock, deadline, cfg.dispense_poll_s, predicted_full)
    devices.stop_dispense()
    clock.sleep_s(2.0)  # let the reading settle
    added = sensors.scale().mass_g - m0
    if not reached:
        raise fail("timeout", f"dispensing {volume_ml:g} mL of {reagent} into {vessel}: the scale shows "
                   f"{added:.2f} g of {target_g:.2f} g", object_id=vessel)
    return added
