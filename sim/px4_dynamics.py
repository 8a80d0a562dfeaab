"""Kinematic multicopter: a point mass with PX4-like speed and acceleration limits.

Not a flight-dynamics model: it is what a mission planner needs from a vehicle —
positions that move toward a setpoint at a bounded speed, braking so as to stop on
it, climbing and descending at PX4's default rates, turning at PX4's auto yaw rate —
plus a battery that drains with time in the air. The attitude reported is the tilt a
multicopter needs for the current acceleration (small-angle), so telemetry looks
plausible. All quantities are SI, ENU around the vehicle's home (``u`` = height
above home), yaw in compass degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Battery", "Limits", "PointMass"]

G = 9.81


@dataclass(frozen=True, kw_only=True)
class Limits:
    """Motion limits (PX4 defaults in brackets).

    Parameters
    ----------
    speed_xy_m_s
        Horizontal cruise speed [MPC_XY_CRUISE 5].
    climb_m_s, descent_m_s
        Vertical speed limits [MPC_Z_VEL_MAX_UP 3, MPC_Z_VEL_MAX_DN 1.5].
    acc_xy_m_s2, acc_z_m_s2
        Acceleration limits [MPC_ACC_HOR 3, MPC_ACC_UP_MAX 4].
    yaw_rate_deg_s
        Yaw rate in auto modes [MPC_YAWRAUTO_MAX 45].
    """

    speed_xy_m_s: float = 5.0
    climb_m_s: float = 3.0
    descent_m_s: float = 1.5
    acc_xy_m_s2: float = 3.0
    acc_z_m_s2: float = 4.0
    yaw_rate_deg_s: float = 45.0


def _approach(
    pos: float, vel: float, target: float, vmax: float, acc: float, dt: float
) -> tuple[float, float]:
    """One axis toward ``target``: brake-aware speed command, acceleration-limited."""
    d = target - pos
    v_cmd = math.copysign(min(vmax, math.sqrt(2.0 * acc * abs(d))), d) if d else 0.0
    dv = max(-acc * dt, min(acc * dt, v_cmd - vel))
    vel += dv
    nxt = pos + vel * dt
    if (target - nxt) * d <= 0 and abs(vel) <= acc * dt * 1.5:
        return target, 0.0  # arrived: snap instead of dithering around the setpoint
    return nxt, vel


def wrap180(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


@dataclass
class PointMass:
    """Vehicle state, ENU metres around home; ``u`` ≥ 0 (the ground)."""

    e: float = 0.0
    n: float = 0.0
    u: float = 0.0
    ve: float = 0.0
    vn: float = 0.0
    vu: float = 0.0
    yaw_deg: float = 0.0
    ae: float = 0.0
    an: float = 0.0

    def step(
        self,
        dt: float,
        target: tuple[float, float, float] | None,
        limits: Limits,
        *,
        yaw_target_deg: float | None = None,
        speed_xy_m_s: float | None = None,
        descent_m_s: float | None = None,
    ) -> None:
        """Advance ``dt`` seconds toward ``target`` (``None``: stop where you are)."""
        if target is None:
            target = (self.e, self.n, self.u)
        te, tn, tu = target
        vmax = limits.speed_xy_m_s if speed_xy_m_s is None else speed_xy_m_s
        acc = limits.acc_xy_m_s2
        de, dn = te - self.e, tn - self.n
        dist = math.hypot(de, dn)
        ve0, vn0 = self.ve, self.vn
        # Velocity command on the braking curve toward the target, reached with bounded
        # acceleration (so turns and stops take the time they take).
        sp_cmd = min(vmax, math.sqrt(2.0 * acc * dist)) if dist > 0 else 0.0
        ce, cn = (de / dist * sp_cmd, dn / dist * sp_cmd) if dist > 0 else (0.0, 0.0)
        dve, dvn = ce - self.ve, cn - self.vn
        mag = math.hypot(dve, dvn)
        if mag > acc * dt:
            dve, dvn = dve * acc * dt / mag, dvn * acc * dt / mag
        self.ve += dve
        self.vn += dvn
        step = math.hypot(self.ve, self.vn) * dt
        if dist <= step + 1e-6 and math.hypot(self.ve, self.vn) <= 2.0 * acc * dt:
            self.e, self.n, self.ve, self.vn = te, tn, 0.0, 0.0
        else:
            self.e += self.ve * dt
            self.n += self.vn * dt
        self.ae = max(-acc, min(acc, (self.ve - ve0) / dt)) if dt > 0 else 0.0
        self.an = max(-acc, min(acc, (self.vn - vn0) / dt)) if dt > 0 else 0.0
        v_up = limits.climb_m_s
        v_dn = limits.descent_m_s if descent_m_s is None else descent_m_s
        vlim = v_up if tu >= self.u else v_dn
        self.u, self.vu = _approach(self.u, self.vu, tu, vlim, limits.acc_z_m_s2, dt)
        if self.u <= 0.0:
            self.u, self.vu = 0.0, max(0.0, self.vu)
        if yaw_target_deg is not None and math.isfinite(yaw_target_deg):
            err = wrap180(yaw_target_deg - self.yaw_deg)
            turn = max(-limits.yaw_rate_deg_s * dt, min(limits.yaw_rate_deg_s * dt, err))
            self.yaw_deg = (self.yaw_deg + turn) % 360.0

    def stop(self) -> None:
        self.ve = self.vn = self.vu = self.ae = self.an = 0.0

    def tilt_deg(self) -> tuple[float, float]:
        """``(roll_deg, pitch_deg)`` a multicopter needs for the current acceleration."""
        yaw = math.radians(self.yaw_deg)
        # Body axes: forward = (sin yaw, cos yaw), right = (cos yaw, -sin yaw) in EN.
        a_fwd = self.ae * math.sin(yaw) + self.an * math.cos(yaw)
        a_right = self.ae * math.cos(yaw) - self.an * math.sin(yaw)
        pitch = -math.degrees(math.atan2(a_fwd, G))  # nose down to accelerate forward
        roll = math.degrees(math.atan2(a_right, G))
        return roll, pitch


@dataclass
class Battery:
    """A 4S LiPo draining linearly with time: voltage from 16.8 V full to 14.0 V empty.

    Parameters
    ----------
    capacity_mah
        Capacity; with ``flying_current_a`` it sets the flight time.
    flying_current_a, idle_current_a
        Current drawn armed / disarmed.
    """

    capacity_mah: float = 5000.0
    flying_current_a: float = 15.0
    idle_current_a: float = 0.5
    consumed_mah: float = 0.0
    current_a: float = 0.5

    def step(self, dt: float, *, armed: bool) -> None:
        self.current_a = self.flying_current_a if armed else self.idle_current_a
        self.consumed_mah = min(self.capacity_mah, self.consumed_mah + self.current_a * dt / 3.6)

    @property
    def remaining(self) -> float:
        """Fraction left, ``[0, 1]``."""
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    @property
    def voltage_v(self) -> float:
        sag = 0.3 if self.current_a > 5 else 0.0
        return 14.0 + 2.8 * self.remaining - sag
