"""First-contact guard: the slave's answer to delay at contact onset (beyond the paper).

Under a round-trip delay T the master learns of a new contact only T after the slave
touched; until then its virtual environment is empty, the operator keeps pushing, and a
position-controlled slave would follow the command deep into the object (at 4 cm/s and
T = 1 s: 4 cm into silicone, tens of newtons). The guard bounds this, per world axis i:

1. *Onset*: the estimator reports a new contact on axis i at slave tick ``k_on``, with
   contact-force direction ``d_i``. The guard becomes active.
2. *Hold the depth*: once the measured force reaches ``force_N`` (``d_i f_i ≥ force_N``) the
   tip position ``x_lim`` is latched, and commands deeper than it are clamped to it
   (deeper ⇔ ``−d_i x`` larger). Below ``force_N`` the slave follows the master as usual.
3. *Hand over*: when a command arrives that the master generated while its virtual
   environment held a contact model on axis i (``PoseCommand.ve_contact``), the master
   renders the contact (it keeps a model after a release, so a bounce and re-touch needs
   no new round trip).
   ``x_lim`` then moves toward the commanded position at ``release_rate_m_per_s``, and no
   faster than lets the force grow by ``release_force_rate_N_per_s`` at the local
   stiffness ``f/δ`` the slave measures (the master's VE settles its surface at a
   JND-limited rate too: on a stiff plate a fixed 10 mm/s would add 200 N/s while the
   master is still deep inside), and the guard ends when the command is no deeper than
   ``x_lim``. After the hand-over the slave follows the force the master renders
   (``PoseCommand.f_rendered_N``, ``f̂`` below), both ways, with ``f_s = d_i f_i`` and
   ``f_r = max(d_i f̂_i, 0)``::

       f_hi = (1 + jnd_fraction) f_r + jnd_floor_N                        (G1)
       f_s ≥ f_r:   x_lim goes no deeper                                   (G2)
       f_s > f_hi:  x_lim backs off by min(rate·T, (f_s − f_hi)/(f_s/δ))  (G3)

   Under a long delay the master is inside the object when its first model arrives: its
   VE shifts the surface to where it is and takes that offset out over seconds
   (:mod:`mmt.master.virtual_env`), so for that long master and slave positions disagree
   while their forces must not. Without (G2) the slave followed a master sinking into a
   too-soft first model to twice the force the operator felt; without (G3) it kept the
   force of a master that had since backed off (README, "MMT under delay"). With both
   the slave's force stays within a JND of the master's until the positions agree again.
   The rates use the stiffness the slave measures, never below ``k_c``, the contact's
   ``f/δ`` last read in firm contact (``d_i f_i ≥ tentative_force_N``)::

       k_loc = max(f_s/δ, k_c)                                             (G5)
       f_r < jnd_floor_N:   x_lim goes no deeper                           (G6)

   (G5): at 0 N the local ``f/δ`` is 0 and the rate limit fell back to the distance rate
   (10 mm/s, 200 N/s on the steel plate). (G6): a master that renders nothing feels no
   object, so the slave has none to press on; before, each reading below 0 N (the mount's
   ringing, noise) let the latch advance, and under 100 ms the slave chattered on the
   steel plate for 0.4 s (touch / lift-off at 25 Hz, true-force spikes to 5 N) while the
   master's shifted surface came out under a withdrawing hand (README, "MMT under delay").
4. The guard ends at once when the estimator reports the contact over, except after a
   hand-over with a latch (eq. G8): the estimator's contact ended because the slave
   backed off to the master's 0 N, while the command (the master's handle, its surface
   shifted) may still lie deep inside the object. The latch then stays, the force laws
   act as above (no back-off: off the object there is nothing to leave), and the guard
   ends when the command is no deeper than the latch. While the command still flags the
   model, and for ``lift_hold_s`` after it stopped (the master keeps a released model up
   to ``VirtualEnvConfig.keep_s``; it may also have forgotten it), the latch holds; then
   it comes back at the release rates (G5), so a master without a model gets a touch::

       lifted, f_r < jnd_floor_N, < lift_hold_s since ve_contact:  x_lim holds    (G8)

   Before, the guard forgot the latch and the slave dropped onto the object after the
   handle: an impact, a new contact, and the chatter again.
5. *Re-touch* (eq. G7): a contact that starts while the command already flags a model
   (the master kept one) was handed over at once and the guard stood aside: the slave
   followed a handle its master's shifted surface held 1 mm inside the steel plate, at
   0 N rendered, to 26 N (seed 2 at 100 ms). Now such a contact is latched like a first
   one (``tentative_force_N`` / ``force_N``), but only when it presses more than a JND
   above the rendered force (``d_i f_i > f_hi``, eq. G1); the hand-over's laws then take
   it back into the band. Without ``f_rendered_N`` it stands aside as before.

*Tentative contacts* (issue 13): while the estimator has not confirmed the contact, the
master renders it at most at its tentative cap (``VirtualEnvConfig.tentative_force_N``,
0.4 N), so the slave latches its depth from the lower ``tentative_force_N`` (1.5 N):
otherwise it follows an operator who feels next to nothing ``confirm_time_s`` deeper into
a stiff object (onset peak 5.35 N instead of 3.47 N on the steel plate). Once confirmed,
a latch below ``force_N`` that the master has not yet taken over (delay) moves on toward
``force_N`` at the release rates, so under delay the slave presses as far as before the
hand-over and the first model is identified from as much of the touch as before.

*Probing* (while the master has no model yet): a latched, confirmed, not yet handed-over
contact is held at one depth for up to a round trip. One static operating point does
not identify the object: ``f = K (o − p)`` at one ``p`` is satisfied by every pair
``(K, o)`` on a line, so the first model the master gets (and the origin refits of the
first 0.9 s) rest on whatever the impact left, until the hand-over's ramp. So the
latch, ``probe_wait_s`` after it was set, retreats and returns periodically, never
deeper than the latch::

    x_probe(t) = x_lim + d_i · A (1 − cos 2π f_p t) / 2,  A = probe_depth · f_0 / (f_0/δ_0)  (G4)

(``f_0``, ``δ_0``: force and estimated penetration when the probe starts: the force
swings between ``f_0`` and ``(1 − probe_depth) f_0``). The contact never opens, the force
never exceeds the hold's, and the estimator sees a force range. At the hand-over the probe
stops where it is (the latch continues from there). The command shaper treats the
guard's clamp as a *contact stop* (:meth:`mmt.slave.command_shaper.CommandShaper.shape`):
the reference stops at it instead of braking past it within the shaper's acceleration
limit.

With zero delay the hand-over comes within a few ticks, before ``force_N`` is reached,
so the guard does nothing. Pure: state and inputs in, a clamped command out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mmt.core.configio import require_positive, require_range
from mmt.core.perception import JND_FLOOR_N, JND_FRACTION

__all__ = ["ContactGuard", "ContactGuardConfig"]

_B8 = np.dtype(np.bool_)
_I8 = np.dtype(np.int8)
_F64 = np.dtype(np.float64)


def _as_list(a: Any, dtype: np.dtype[Any], conv: type) -> list[Any]:
    """``[conv(x) for x in np.asarray(a).tolist()]``; an array of ``dtype`` (the
    estimator's and the messages' own) gives those Python values by ``tolist`` alone."""
    arr = np.asarray(a)
    if arr.dtype is dtype:
        out: list[Any] = arr.tolist()
        return out
    return [conv(x) for x in arr.tolist()]


@dataclass(frozen=True)
class ContactGuardConfig:
    """``force_N``: force at which the slave stops pressing deeper before the master has
    the model; ``release_rate_m_per_s`` / ``release_force_rate_N_per_s``: how fast the
    latched depth follows the master after the hand-over; ``jnd_fraction``, ``jnd_floor_N``:
    how much harder than the master renders the slave may press before it backs off
    (the force JND, 10 % + 0.05 N); ``tentative_force_N``: the latch force while the
    estimator has not confirmed the contact (module doc, tentative contacts);
    ``probe_depth``, ``probe_hz``, ``probe_wait_s``: the probe of a hold for a master that
    has no model yet (module doc, eq. G4; ``probe_depth = 0``: off)."""

    enabled: bool = True
    force_N: float = 3.0
    tentative_force_N: float = 1.5
    release_rate_m_per_s: float = 0.01
    release_force_rate_N_per_s: float = 20.0
    jnd_fraction: float = JND_FRACTION
    jnd_floor_N: float = JND_FLOOR_N
    probe_depth: float = 0.5
    probe_hz: float = 2.0
    probe_wait_s: float = 0.05
    lift_hold_s: float = 0.5

    def __post_init__(self) -> None:
        require_positive("force_N", self.force_N)
        require_positive("tentative_force_N", self.tentative_force_N)
        require_positive("jnd_fraction", self.jnd_fraction)
        require_positive("jnd_floor_N", self.jnd_floor_N)
        require_range("probe_depth", self.probe_depth, 0.0, 0.9)
        require_positive("probe_hz", self.probe_hz)
        require_range("probe_wait_s", self.probe_wait_s, 0.0, 10.0)
        require_range("lift_hold_s", self.lift_hold_s, 0.0, 10.0)
        require_positive("release_rate_m_per_s", self.release_rate_m_per_s)
        require_positive("release_force_rate_N_per_s", self.release_force_rate_N_per_s)


class ContactGuard:
    """Per-axis guard state (see module doc)."""

    def __init__(self, config: ContactGuardConfig | None = None, dt_s: float = 0.001) -> None:
        self.config = config if config is not None else ContactGuardConfig()
        self.dt_s = dt_s
        self.active = [False, False, False]
        self.k_on = [0, 0, 0]
        self.direction = [0, 0, 0]
        self.x_lim: list[float] = [math.nan, math.nan, math.nan]
        self.handed_over = [False, False, False]
        self.clamped_ticks = 0
        self._probe_k0 = [-1, -1, -1]  # tick the probe started (−1: none)
        self._probe_amp = [0.0, 0.0, 0.0]  # its depth (m)
        self._lat_k = [0, 0, 0]  # tick the latch was set
        self._k_ref = [0.0, 0.0, 0.0]  # k_c: the contact's stiffness f/δ in firm contact (G5)
        self._retouch = [False, False, False]  # the master had a model at the onset (G7)
        self._lift_k = [-1, -1, -1]  # lifted off: tick the master's ve_contact went (G8)
        self._lift_hold = round(self.config.lift_hold_s / dt_s)
        self._probe_wait = round(self.config.probe_wait_s / dt_s)

    def _probe_offset(self, i: int, k: int) -> float:
        """The probe's retreat from the latch at tick k (m, ≥ 0), eq. (G4)."""
        if self._probe_k0[i] < 0:
            return 0.0
        t = (k - self._probe_k0[i]) * self.dt_s
        return 0.5 * self._probe_amp[i] * (1.0 - math.cos(2.0 * math.pi * self.config.probe_hz * t))

    def restart(self) -> None:
        """Forget every axis' state (a new master: it has no model yet); counts kept."""
        self.active = [False, False, False]
        self.k_on = [0, 0, 0]
        self.direction = [0, 0, 0]
        self.x_lim = [math.nan, math.nan, math.nan]
        self.handed_over = [False, False, False]
        self._probe_k0 = [-1, -1, -1]
        self._k_ref = [0.0, 0.0, 0.0]
        self._retouch = [False, False, False]
        self._lift_k = [-1, -1, -1]

    def limit(
        self,
        k: int,
        p_cmd_m: NDArray[np.float64],
        master_has_model: NDArray[np.bool_],
        contact: NDArray[np.bool_],
        direction: NDArray[np.int8],
        p_tip_m: NDArray[np.float64],
        f_meas_N: NDArray[np.float64],
        penetration_m: NDArray[np.float64] | None = None,
        f_rendered_N: NDArray[np.float64] | None = None,
        confirmed: NDArray[np.bool_] | None = None,
    ) -> NDArray[np.float64]:
        """The command to track at tick ``k`` (a copy, clamped where the guard holds).

        ``contact``, ``direction``: the estimator's last output; ``p_tip_m``, ``f_meas_N``:
        the last measured tip position and force; ``master_has_model``: the command's
        ``ve_contact``; ``penetration_m``: the estimator's penetration (for the local
        stiffness that limits the release; without it only the distance rate applies);
        ``f_rendered_N``: the command's rendered force (without it no force bound).
        """
        out = np.array(p_cmd_m, dtype=np.float64)
        if not self.config.enabled:
            return out
        cfg = self.config
        clamped = False
        # plain Python values per axis (what int()/bool()/float() of the items give; numpy
        # scalar indexing costs more than the logic), converted once the first axis needs them
        contact_l: list[bool] = _as_list(contact, _B8, bool)
        dir_l: list[int] = _as_list(direction, _I8, int)
        model_l: list[bool] = _as_list(master_has_model, _B8, bool)
        vals: tuple[Any, ...] | None = None
        out_l: list[float] = out.tolist()
        lifted_l = [False, False, False]
        for i in range(3):
            d = dir_l[i]
            if not contact_l[i] or d == 0:
                if self.active[i] and self.handed_over[i] and not math.isnan(self.x_lim[i]):
                    # lifted off a handed-over hold (eq. G8): the latch stays, the slave does
                    # not drop onto the object after a command the master's shifted surface
                    # keeps inside it
                    d = self.direction[i]
                    lifted_l[i] = True
                    if model_l[i]:
                        self._lift_k[i] = -1
                    elif self._lift_k[i] < 0:
                        self._lift_k[i] = k  # the master marked the model kept from here
                else:
                    self.active[i] = False
                    self.x_lim[i] = math.nan
                    continue
            if not self.active[i] and not self.handed_over[i]:
                self.active[i] = True
                self.k_on[i] = k
                self.direction[i] = d
                # (without the rendered force no JND to hold a re-touch to: as before)
                self._retouch[i] = f_rendered_N is not None and model_l[i]
            if not self.active[i]:
                continue
            if vals is None:
                vals = (
                    _as_list(f_meas_N, _F64, float),
                    _as_list(p_tip_m, _F64, float),
                    None if confirmed is None else _as_list(confirmed, _B8, bool),
                    None if penetration_m is None else _as_list(penetration_m, _F64, float),
                    None if f_rendered_N is None else _as_list(f_rendered_N, _F64, float),
                )
            f_l, tip_l, conf_l, pen_l, f_r_l = vals
            # a tentative contact (not yet confirmed) is held from a lower force
            tentative = conf_l is not None and not conf_l[i]
            f_latch = cfg.tentative_force_N if tentative else cfg.force_N
            f_i = f_l[i]
            lifted = lifted_l[i]
            if (
                not lifted
                and pen_l is not None
                and d * f_i >= cfg.tentative_force_N
                and pen_l[i] > 0.0
            ):
                # k_c (eq. G5): the stiffness the slave measures in firm contact
                self._k_ref[i] = d * f_i / max(pen_l[i], 1e-6)
            if math.isnan(self.x_lim[i]) and d * f_i >= f_latch:
                if self._retouch[i] and f_r_l is not None:
                    # a re-touch (eq. G7): latched only if it presses over a JND harder than
                    # the master renders; the hand-over's laws (G1-G3) then take it back
                    f_r0 = max(d * f_r_l[i], 0.0)
                    if d * f_i > (1.0 + cfg.jnd_fraction) * f_r0 + cfg.jnd_floor_N:
                        self.x_lim[i] = tip_l[i]
                        self._lat_k[i] = k
                else:
                    self.x_lim[i] = tip_l[i]
                    self._lat_k[i] = k
            if model_l[i] and not self.handed_over[i]:
                self.handed_over[i] = True
            lim = self.x_lim[i]
            if math.isnan(lim):
                if self.handed_over[i] and not self._retouch[i]:
                    self.active[i] = False
                continue
            if self.handed_over[i] and self._probe_k0[i] >= 0:
                # the probe ends at the hand-over where it stands (no step back to the latch)
                self.x_lim[i] = lim = lim + d * self._probe_offset(i, k)
                self._probe_k0[i] = -1
            deeper = -d * (out_l[i] - lim)  # > 0: the command goes deeper than the latch
            # confirmed, the master has no model yet, latched below force_N (a tentative
            # latch): it moves on toward force_N at the release rates (no JND bound: the
            # master renders nothing yet), then holds as a latch at force_N would
            moving_on = (
                not self.handed_over[i]
                and not tentative
                and self._probe_k0[i] < 0
                and deeper > 0.0
                and d * f_i < cfg.force_N
            )
            if self.handed_over[i] or moving_on:
                if deeper <= 0.0:
                    self.active[i] = False
                    continue
                rate = cfg.release_rate_m_per_s
                if pen_l is not None:
                    pen = pen_l[i]
                    # eq. (G5): never softer than the contact measured in firm contact
                    k_loc = max(max(d * f_i, 0.0) / max(pen, 1e-4), self._k_ref[i])
                    if k_loc > 0.0:
                        rate = min(rate, cfg.release_force_rate_N_per_s / k_loc)
                step = rate * self.dt_s
                back = 0.0
                if f_r_l is not None and self.handed_over[i]:
                    f_r = max(d * f_r_l[i], 0.0)
                    f_s = d * f_i
                    f_hi = (1.0 + cfg.jnd_fraction) * f_r + cfg.jnd_floor_N  # eq. (G1)
                    if lifted:
                        # eq. (G8): off the object, the force is the sensor's noise; held
                        # while the master may keep its model, then a gentle approach
                        waited = self._lift_k[i] >= 0 and k - self._lift_k[i] >= self._lift_hold
                        if f_r < cfg.jnd_floor_N and not waited:
                            step = 0.0
                    elif f_s >= f_r or f_r < cfg.jnd_floor_N:
                        # eq. (G2, G6): the slave already presses as hard as the master feels,
                        # or the master feels nothing: no deeper
                        step = 0.0
                    if f_s > f_hi and not lifted:  # eq. (G2); lifted off: nothing to leave
                        # more than a JND above: back off into the band at the release rates
                        k_b = (
                            max(max(f_s, 0.0) / max(pen_l[i], 1e-4), self._k_ref[i])
                            if (pen_l is not None)
                            else 0.0
                        )
                        back = rate * self.dt_s
                        if k_b > 0.0:
                            back = min(back, (f_s - f_hi) / k_b)  # eq. (G3)
                self.x_lim[i] = lim = lim - d * min(step, deeper) + d * back
                deeper = -d * (out_l[i] - lim)
            elif (
                cfg.probe_depth > 0.0
                and not self.handed_over[i]
                and not tentative
                and pen_l is not None
                and (self._probe_k0[i] >= 0 or k - self._lat_k[i] >= self._probe_wait)
            ):
                # holding for a master that has no model yet: probe (module doc, eq. G4)
                if self._probe_k0[i] < 0:
                    f_h = max(d * f_i, 0.0)
                    k_h = f_h / max(pen_l[i], 1e-4)
                    self._probe_k0[i] = k
                    self._probe_amp[i] = cfg.probe_depth * f_h / k_h if k_h > 0.0 else 0.0
                lim = lim + d * self._probe_offset(i, k)
                deeper = -d * (out_l[i] - lim)
            if deeper > 0.0:
                out_l[i] = lim
                clamped = True
        for i in range(3):
            if not contact_l[i] and not (lifted_l[i] and self.active[i]):
                self.handed_over[i] = False
                self._k_ref[i] = 0.0
                self._retouch[i] = False
            if not lifted_l[i] or not self.active[i]:
                self._lift_k[i] = -1
            if not self.active[i]:
                self._probe_k0[i] = -1
        if clamped:
            self.clamped_ticks += 1
            return np.array(out_l)
        return out
