"""Robot motion: the kinematic bicycle model of the car, the unicycle of the ground robot, and the
path followers that turn a planned pose sequence into steering and speed commands.

The car's reference point is the centre of its rear axle (as for Reeds-Shepp curves): with
wheelbase L and steering angle delta the path curvature is kappa = tan(delta) / L, so constant
steering drives a circle of radius L / tan(delta). One step integrates that arc exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from carexplore.config import Pose2, RobotConfig


def wrap_angle(a: float) -> float:
    """The angle in [-pi, pi) [rad]."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _arc_step(pose: Pose2, curvature: float, ds_m: float, dtheta: float) -> Pose2:
    """Move along a circular arc (straight line when dtheta ~ 0): ds along the heading, turning by
    dtheta. Exact for constant controls."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    if abs(dtheta) < 1e-9 or abs(curvature) < 1e-12:
        # Straight, with the midpoint heading so that tiny turns stay second-order accurate.
        x += ds_m * math.cos(th + 0.5 * dtheta)
        y += ds_m * math.sin(th + 0.5 * dtheta)
    else:
        r = 1.0 / curvature  # [m] signed radius, centre at (x - r sin th, y + r cos th)
        x += r * (math.sin(th + dtheta) - math.sin(th))
        y -= r * (math.cos(th + dtheta) - math.cos(th))
    return np.array([x, y, wrap_angle(th + dtheta)])


def bicycle_step(pose: Pose2, steer_rad: float, speed_mps: float, wheelbase_m: float,
                 dt_s: float) -> Pose2:
    """The kinematic bicycle model (rear-axle reference) over dt at constant steer and speed.

    x' = v cos th, y' = v sin th, th' = v tan(delta) / L, integrated in closed form (an arc of
    radius L / tan(delta)). Negative speed drives in reverse. Returns a new (3,) pose."""
    curvature = math.tan(steer_rad) / wheelbase_m  # [1/m]
    ds = speed_mps * dt_s  # [m] signed
    return _arc_step(pose, curvature, ds, curvature * ds)


def unicycle_step(pose: Pose2, yaw_rate_radps: float, speed_mps: float, dt_s: float) -> Pose2:
    """The unicycle (ground robot, body-centre reference) over dt at constant yaw rate and speed:
    x' = v cos th, y' = v sin th, th' = omega. Exact; speed 0 turns in place."""
    dtheta = yaw_rate_radps * dt_s
    ds = speed_mps * dt_s
    if abs(ds) < 1e-15:
        return np.array([float(pose[0]), float(pose[1]), wrap_angle(float(pose[2]) + dtheta)])
    return _arc_step(pose, dtheta / ds, ds, dtheta)


def _split(
    poses: NDArray[np.float64], gears: NDArray[np.int8]
) -> list[tuple[NDArray[np.float64], int, NDArray[np.float64]]]:
    """A path as single-gear segments (poses (k, 3), gear, arc length (k,)); validates input.

    Split at gear changes, and where the path doubles back (turns by more than 90 deg between
    consecutive steps): there the two legs overlap and the closest point would be ambiguous, so
    each leg's end must be reached before the next leg starts. Empty for a single point."""
    p = np.asarray(poses, dtype=np.float64)
    g = np.asarray(gears)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
        raise ValueError(f"poses: expected shape (K, 3) with K >= 1, got {p.shape}")
    if g.shape != (p.shape[0],):
        raise ValueError(f"gears: expected shape ({p.shape[0]},) like poses, got {g.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("poses: contains a non-finite value")
    if not np.all((g == 1) | (g == -1)):
        raise ValueError("gears: every entry must be +1 (forward) or -1 (reverse)")
    motion = g[:-1] if p.shape[0] > 1 else g
    d = np.diff(p[:, :2], axis=0)
    back = np.einsum("ij,ij->i", d[:-1], d[1:]) < 0.0
    cusps = [0] + [k for k in range(1, len(motion)) if motion[k] != motion[k - 1] or back[k - 1]]
    cusps.append(p.shape[0] - 1)
    segments = []
    for a, b in zip(cusps[:-1], cusps[1:], strict=True):
        seg = p[a : b + 1]
        steps = np.hypot(*np.diff(seg[:, :2], axis=0).T)
        keep = np.concatenate([[True], steps > 1e-9])  # drop repeated points
        seg = seg[keep]
        if seg.shape[0] >= 2:
            s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(seg[:, :2], axis=0).T))])
            segments.append((seg, int(motion[a]), s))
    return segments


class _Tracker:
    """Path bookkeeping shared by the followers: the path split at cusps into single-gear
    segments, monotone progress along the current one, and a look-ahead point that continues
    straight past the segment's end (so the robot lines up with the final direction)."""

    def __init__(self, robot_cfg: RobotConfig) -> None:
        self.cfg = robot_cfg
        self.done = True  # no path yet
        self._segments: list[tuple[NDArray[np.float64], int, NDArray[np.float64]]] = []
        self._seg = 0
        self._idx = 0  # polyline piece of the current segment holding the last projection
        self.path_error_m = 0.0  # [m] distance to the path's closest point at the last control
        self.remaining_m = 0.0  # [m] left on the segment followed at the last control
        # [m] per segment: how near its end the next one starts (see set_path; the last
        # segment's end is the path's, reached within goal_tolerance_m)
        self._cusp_tols: list[float] = []

    def set_path(
        self,
        poses: NDArray[np.float64],
        gears: NDArray[np.int8],
        *,
        cusp_tolerance_m: float | None = None,
    ) -> None:
        """Follow `poses (K, 3)`; `gears[k]` (+1 forward, -1 reverse) is the gear of the motion
        from pose k to k + 1 (the last entry repeats the one before). The next leg starts
        within `cusp_tolerance_m` of a cusp (None: `goal_tolerance_m`, as at the path's end)."""
        tol = self._tolerance(cusp_tolerance_m)
        self._segments = _split(poses, gears)
        if not self._segments:  # a single point: nothing to drive, done at the first control()
            p = np.asarray(poses, dtype=np.float64)
            self._segments.append((np.vstack([p[-1], p[-1]]), 1, np.array([0.0, 0.0])))
        self._cusp_tols = [tol] * len(self._segments)
        self._seg = 0
        self._idx = 0
        self.path_error_m = 0.0
        self.remaining_m = float(self._segments[0][2][-1])
        self.done = False

    def _tolerance(self, cusp_tolerance_m: float | None) -> float:
        tol = self.cfg.goal_tolerance_m if cusp_tolerance_m is None else float(cusp_tolerance_m)
        if not (math.isfinite(tol) and tol > 0.0):
            raise ValueError(f"cusp_tolerance_m: expected a finite value > 0, got {tol!r}")
        return tol

    def extend(
        self,
        poses: NDArray[np.float64],
        gears: NDArray[np.int8],
        *,
        cusp_tolerance_m: float | None = None,
    ) -> bool:
        """Continue the path being followed with `poses` (K, 3) and `gears` (as `set_path`),
        which start at its end pose. Where the extension's first gear is the gear of the last
        segment and the joint does not double back, the two run on as one segment, so that
        the speed plan does not brake to a stop at the old end. Returns whether it did (False:
        the extension's segments follow the old end, a cusp, stopped at as before, within the
        old path's tolerance). The extension's cusps keep its own `cusp_tolerance_m` (as
        `set_path`), not the old path's: a multi-point turn appended to a plain path is
        followed as one set on its own."""
        if self.done or not self._segments:
            raise ValueError("extend: no path is being followed")
        tol = self._tolerance(cusp_tolerance_m)
        new = _split(poses, gears)
        if not new:
            return False
        seg, gear, s = self._segments[-1]
        nseg, _, ns = new[0]
        joint = np.hypot(*(nseg[0, :2] - seg[-1, :2]))
        if joint > 1e-6:
            raise ValueError(
                f"extend: the extension starts {joint:.3f} m from the path's end; it must start "
                "at the end pose"
            )
        merged = self._continues(new[0])
        if merged:
            s_all = np.concatenate([s, s[-1] + ns[1:]])
            self._segments[-1] = (np.vstack([seg, nseg[1:]]), gear, s_all)
            self._cusp_tols[-1] = tol  # its end is now the extension's first cusp
            new = new[1:]
        self._segments.extend(new)
        self._cusp_tols.extend([tol] * len(new))
        return merged

    def _continues(self, first: tuple[NDArray[np.float64], int, NDArray[np.float64]]) -> bool:
        seg, gear, _ = self._segments[-1]
        nseg, ngear, _ = first
        d_old = seg[-1, :2] - seg[-2, :2]
        d_new = nseg[1, :2] - nseg[0, :2]
        return ngear == gear and float(np.dot(d_old, d_new)) >= 0.0

    def continues(self, poses: NDArray[np.float64], gears: NDArray[np.int8]) -> bool:
        """Whether `extend` would run `poses` on from the path's last segment without a stop
        (same gear, no doubling back at the joint)."""
        if self.done or not self._segments:
            return False
        new = _split(poses, gears)
        return bool(new) and self._continues(new[0])

    @property
    def on_last_segment(self) -> bool:
        """Whether the segment being followed is the path's last (no cusp left before its end)."""
        return not self.done and self._seg == len(self._segments) - 1

    def remaining_poses(self) -> NDArray[np.float64]:
        """(K, 3) the path from the piece holding the last projection to its end."""
        segs = self._segments[self._seg :]
        parts = [segs[0][0][self._idx :]] + [seg[1:] for seg, _, _ in segs[1:]]
        return np.vstack(parts)

    @property
    def end_pose(self) -> NDArray[np.float64]:
        """(3,) the last pose of the path."""
        return self._segments[-1][0][-1].copy()

    @property
    def gear(self) -> int:
        """+1 / -1 of the segment being followed."""
        return self._segments[self._seg][1] if self._segments else 1

    def _project(self, xy: NDArray[np.float64]) -> tuple[float, float]:
        """(arc length of the closest point, its distance) on the current segment, searching
        forward from the last projection only, within look-ahead + 0.5 m (no jumping ahead to
        a later pass near the same place)."""
        seg, _, s = self._segments[self._seg]
        best_d, best_s, best_i = math.inf, s[self._idx], self._idx
        limit = s[self._idx] + self.cfg.lookahead_m + 0.5
        for i in range(self._idx, seg.shape[0] - 1):
            if s[i] > limit:
                break
            a, b = seg[i, :2], seg[i + 1, :2]
            ab = b - a
            ab2 = float(np.dot(ab, ab))
            t = min(max(float(np.dot(xy - a, ab)) / ab2, 0.0), 1.0) if ab2 > 0 else 0.0
            d = float(np.hypot(*(a + t * ab - xy)))
            if d < best_d:
                best_d, best_s, best_i = d, s[i] + t * (s[i + 1] - s[i]), i
        self._idx = best_i
        return best_s, best_d

    def _point_at(self, s_m: float) -> NDArray[np.float64]:
        """The point at arc length s on the current segment, continued straight past its end."""
        seg, _, s = self._segments[self._seg]
        if s_m >= s[-1]:
            end, before = seg[-1, :2], seg[-2, :2]
            d = end - before
            n = float(np.hypot(*d))
            return end + (s_m - s[-1]) * d / n if n > 0 else end.copy()
        i = int(np.searchsorted(s, s_m, side="right")) - 1
        t = (s_m - s[i]) / (s[i + 1] - s[i])
        return seg[i, :2] + t * (seg[i + 1, :2] - seg[i, :2])

    def _advance(self, xy: NDArray[np.float64]) -> tuple[float, float] | None:
        """Move on to the next segment when the current one's end is reached: within the
        path's cusp tolerance of a cusp, `goal_tolerance_m` of the path's end, or passed (the
        closest point is within the look-ahead of the end and the robot is beyond the end in
        the direction of motion). Returns (arc length, remaining length) on the segment now
        followed, None when the path is done."""
        while True:
            seg, _, s = self._segments[self._seg]
            s_proj, self.path_error_m = self._project(xy)
            end, before = seg[-1, :2], seg[-2, :2]
            to_end = end - xy
            dist = float(np.hypot(*to_end))
            near_end = s[-1] - s_proj < self.cfg.lookahead_m  # (a long segment may wind back)
            passed = near_end and float(np.dot(to_end, end - before)) <= 0.0
            last = self._seg + 1 == len(self._segments)
            tol = self.cfg.goal_tolerance_m if last else self._cusp_tols[self._seg]
            if dist < tol or passed:
                if last:
                    self.done = True
                    return None
                self._seg += 1
                self._idx = 0
                continue
            self.remaining_m = s[-1] - s_proj
            return s_proj, self.remaining_m

    def _gear_speed(self) -> float:
        """[m/s] full speed in the current segment's gear."""
        return self.cfg.max_speed_mps if self.gear > 0 else self.cfg.max_reverse_mps

    def brake_distance_m(self) -> float:
        """[m] how far before the current segment's end `_speed` starts braking from full
        speed in its gear, plus one control step."""
        v = self._gear_speed()
        return v * v / (2.0 * self.cfg.max_accel_mps2) + v * self.cfg.control_dt_s

    def _speed(self, remaining_m: float, v_max: float) -> float:
        """[m/s] >= 0: full speed, braking at max_accel to stop at the segment's end (a cusp or
        the goal), never below a creep speed that still reaches it."""
        v_brake = math.sqrt(2.0 * self.cfg.max_accel_mps2 * max(remaining_m, 0.0))
        return min(v_max, max(v_brake, 0.1 * v_max))


class PathFollower(_Tracker):
    """Rear-wheel position feedback for the car, forward and reverse, through cusps.

    The rear axle tracks the closest point of the path (Paden et al., "A survey of motion
    planning and control techniques for self-driving urban vehicles", IEEE T-IV 2016, §V-B.2;
    Samson 1995). With e the signed lateral error (left of the direction of motion), e_th the
    heading error and kappa the path's curvature at the closest point, the commanded curvature is

        c = kappa cos(e_th) / (1 - kappa e) - k_th e_th - k_e e sin(e_th) / e_th

    and the steering delta = atan(L c). Linearised on a straight path the errors obey
    e'' + k_th e' + k_e e = 0 per metre travelled; the gains k_e = 2 / l^2, k_th = 2 sqrt(k_e)
    (critical damping) come from the look-ahead l = lookahead_m. Unlike pure pursuit this also
    steers the heading onto the path's, so each short manoeuvre of a Reeds-Shepp path ends near
    its cusp pose. In reverse the same law runs in the frame of the direction of motion (heading
    + pi) with the steering's sign flipped (there dheading/ds = -tan(delta) / L). Speed brakes
    to a stop at each cusp and at the end, and keeps the lateral acceleration v^2 |tan(delta)| / L
    within `max_lateral_accel_mps2`.
    """

    def control(self, pose: Pose2) -> tuple[float, float]:
        """(steer [rad], speed [m/s]) toward the path; speed < 0 is reverse; (0, 0) once done."""
        if self.done:
            return 0.0, 0.0
        xy = np.asarray(pose[:2], dtype=np.float64)
        prog = self._advance(xy)
        if prog is None:
            return 0.0, 0.0
        s_proj, remaining = prog
        gear = self.gear
        seg, _, s = self._segments[self._seg]
        i = self._idx
        ds = s[i + 1] - s[i]
        t = min(max((s_proj - s[i]) / ds, 0.0), 1.0)
        dyaw = wrap_angle(seg[i + 1, 2] - seg[i, 2])
        kappa = dyaw / ds  # [1/m] path curvature, per metre of motion in either gear
        ref = seg[i, :2] + t * (seg[i + 1, :2] - seg[i, :2])
        flip = 0.0 if gear > 0 else math.pi  # headings of the direction of motion
        phi_ref = seg[i, 2] + t * dyaw + flip
        e_th = wrap_angle(float(pose[2]) + flip - phi_ref)
        dx, dy = xy - ref
        e = math.cos(phi_ref) * dy - math.sin(phi_ref) * dx  # [m] left of the motion
        k_e = 2.0 / self.cfg.lookahead_m**2  # [1/m^2]
        k_th = 2.0 * math.sqrt(k_e)  # [1/m]
        sinc = math.sin(e_th) / e_th if abs(e_th) > 1e-9 else 1.0
        c = kappa * math.cos(e_th) / max(1.0 - kappa * e, 0.2) - k_th * e_th - k_e * e * sinc
        lim = self.cfg.max_steer_rad
        steer = min(max(gear * math.atan(self.cfg.wheelbase_m * c), -lim), lim)
        v = self._speed(remaining, self._gear_speed())
        curv = abs(math.tan(steer)) / self.cfg.wheelbase_m  # [1/m] of the commanded arc
        if curv > 0.0:
            v = min(v, math.sqrt(self.cfg.max_lateral_accel_mps2 / curv))
        return steer, gear * v


class DiskFollower(_Tracker):
    """The ground robot's follower: pure pursuit for a unicycle, turning in place when needed.

    The look-ahead point lies `lookahead_m` along the path; the arc through it has curvature
    kappa = 2 sin(alpha) / l_d (alpha its bearing, l_d its distance), driven at yaw rate
    v kappa, with the speed lowered so that v |kappa| stays within max_yaw_rate (the disk then
    rounds corners on the arc, cutting them by about l_d (1 - cos(alpha))). A point more than
    60 deg off the heading is turned to in place first. Same interface as PathFollower (gears
    are ignored: the disk always drives forward); the first returned value is a yaw rate
    [rad/s], what `World.step` takes for kind "ground". The speed never drops to 0 while a path
    is followed: the robot creeps (turning radius ~1 cm) when it turns in place, so callers
    that skip zero-speed steps still turn.
    """

    def set_path(
        self,
        poses: NDArray[np.float64],
        gears: NDArray[np.int8],
        *,
        cusp_tolerance_m: float | None = None,
    ) -> None:
        super().set_path(
            poses, np.ones(np.asarray(poses).shape[0], dtype=np.int8),
            cusp_tolerance_m=cusp_tolerance_m,
        )
        del gears  # ignored, see the class docstring

    def extend(
        self,
        poses: NDArray[np.float64],
        gears: NDArray[np.int8],
        *,
        cusp_tolerance_m: float | None = None,
    ) -> bool:
        del gears  # ignored, see the class docstring
        return super().extend(
            poses, np.ones(np.asarray(poses).shape[0], dtype=np.int8),
            cusp_tolerance_m=cusp_tolerance_m,
        )

    def control(self, pose: Pose2) -> tuple[float, float]:
        """(yaw rate [rad/s], speed [m/s] >= 0); (0, 0) once done."""
        if self.done:
            return 0.0, 0.0
        xy = np.asarray(pose[:2], dtype=np.float64)
        prog = self._advance(xy)
        if prog is None:
            return 0.0, 0.0
        s_proj, remaining = prog
        target = self._point_at(s_proj + self.cfg.lookahead_m)
        dx, dy = target - xy
        alpha = wrap_angle(math.atan2(dy, dx) - float(pose[2]))
        w_max = self.cfg.max_yaw_rate_radps
        creep = 0.02 * self.cfg.max_speed_mps
        if abs(alpha) > math.pi / 3:
            return math.copysign(w_max, alpha), creep
        kappa = 2.0 * math.sin(alpha) / max(math.hypot(dx, dy), 1e-9)  # [1/m]
        v = self._speed(remaining, self.cfg.max_speed_mps)
        v = max(min(v, w_max / max(abs(kappa), 1e-9)), creep)
        return min(max(v * kappa, -w_max), w_max), v


def make_follower(robot_cfg: RobotConfig) -> PathFollower | DiskFollower:
    """The follower for the robot's kind: PathFollower (car) or DiskFollower (ground)."""
    return PathFollower(robot_cfg) if robot_cfg.kind == "car" else DiskFollower(robot_cfg)
