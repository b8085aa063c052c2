r"""The fliptail in MuJoCo: a world simulated by a physics engine nobody here wrote (issue 19).

The body
--------
:func:`mjcf` writes the body of Section V.A as MJCF: a head and both chains of Fig. 1, n links each of mass m_o,
length 2 l_o and rotational inertia m_o l_o²/3 about the axis through the link's centre parallel to the joint
axes (a slender rod's), joint stiffness k_o = 2.5e-4 κ (hinge ``stiffness``), one motor per joint. Chain ``a``
swims on the +y side with hinge axes −z, chain ``b`` is its mirror with axes +z, so that equal joint angles and
equal motor torques are the mirror-symmetric drive of the paper: both chains get τ. The paper's head is a massless
point; MuJoCo refuses a moving body without mass, so the head carries :data:`HEAD_MASS_FRACTION` of a chain's
mass (2.5e-9 of the body's: below every tolerance the cross-check asserts). A head free to turn (``planar``) needs
a moment of inertia of its own: without one it turns against the first joints' springs at √(2k_o/I_head), a mode
far too stiff for any step; it gets a link's, m_o l_o²/3.

Head (``head``): ``slide``, the paper's constraint, the head on a slide joint along x; or ``planar``, the head
free in x, y and yaw, so that a gait that is not exactly symmetric can turn and drift.

Water (``fluid``):

* ``rft``, the paper's resistive force theory (Section V.A), the forces our exact body uses: on the centre of every
  link f = −μ_n v_n n − μ_t v_t e (v_n, v_t the centre's velocity along the link's normal n and axis e), and the
  moment −μ_n l_o² ω/3 of the distributed normal force. Each is a linear damper in MuJoCo's own terms, written into
  the MJCF: a ``general`` actuator on a site at the link's centre (site transmission, ``gear`` the link's axis, its
  normal or the joint axis), without gain and with the affine bias −μ × the actuator's velocity, which for a site
  transmission is the site's velocity along that direction (its angular velocity, for the moment). MuJoCo evaluates
  actuators at every stage of its RK4 and applies them through its own Jacobians, in C: no callback, and the MJCF
  that ``fliptail mjcf`` writes carries the water, so MuJoCo's viewer shows the body the stack swims. MuJoCo's
  fluid model is off (density = viscosity = 0). The first 2n actuators are the motors; the water's are in actuator
  group 3 (MuJoCo's viewer shows no slider for them; disabling the group turns the water off).
* ``ellipsoid``, MuJoCo's own fluid model on every link's ellipsoid geom (``fluidshape="ellipsoid"``, MuJoCo's
  default ``fluidcoef``: blunt and slender quadratic drag, angular drag, Kutta and Magnus lift, a viscous term),
  in water of ``fluid_density`` and ``fluid_viscosity``; the link is an ellipsoid of semi-axes
  (l_o, thickness/2, width/2): ``link_thickness`` across the link in the swimming plane, ``link_width`` out of it.
  The head is the paper's point, which no water acts on: MuJoCo gives a body without an ellipsoid geom its
  inertia-box water (from the head's tiny mass and a planar head's inertia, a box metres wide), so the head carries
  a point-sized ellipsoid geom whose coefficients are zero (its Stokes and added-mass terms scale with its 1e-6 l_o
  size).

Mirrored
--------
A ``slide`` head holds the body on its line: the mirror-symmetric drive then moves chain ``b`` as chain ``a``'s
mirror image, their y forces cancel in the slide and their x forces are equal. So the plant of a slide head
simulates chain ``a`` alone on half the head (half its mass, and half its water-free geom's size, whose Stokes
term is linear in it): the same motion as both chains, to rounding (test_mujoco, 2e-14 over 5 s for either water),
in half of MuJoCo's work per step. ``fliptail mjcf`` writes both chains, the body a viewer should show;
``MujocoPlant(..., mirrored=False)`` swims them. A ``planar`` head always has both: its chains may part.

The state
---------
:class:`MujocoPlant` is a :class:`~fliptail_sim.plant.Plant`: it reads and writes the stack's state
x = (θ, θ', v, x_o). θ_i is link i's angle from the head's −x axis on chain ``a``, the running sum of its hinge
angles q (Bᵀθ = q); v is the head's velocity along its own axis, x_o the head's x in the world. In MuJoCo a
body has more state than that (chain ``b``, and with a ``planar`` head its y, yaw and their rates): the plant keeps
it. A call of :meth:`MujocoPlant.advance` with the state this plant returned last continues from MuJoCo's full
state; any other state starts the body afresh in that state, mirror-symmetric, the head at (x_o, 0) heading along
+x with no lateral or yaw rate. :meth:`MujocoPlant.take_over` carries the full state to the plant of a changed world.

The torque is held over a call (zero-order hold) and the call is divided into equal steps no longer than ``step``
(:func:`~fliptail_sim.plant.rk4_steps`), each one ``mj_step`` with MuJoCo's RK4 integrator. When MuJoCo finds its
simulation unstable (a non-finite or huge position, velocity or acceleration) it restarts the body from rest and steps on, silently; this
plant returns a non-finite state instead, which the envelope of the simulator and of the offline loop stops.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from typing import Any

import numpy as np
from numba import njit

from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.mujoco_options import MujocoOptions
from fliptail_sim.plant import rk4_steps
from fliptail_sim.state import state_size
from fliptail_sim.validation import ConfigError, FloatArray

#: The head's mass as a fraction of one chain's (MuJoCo needs a moving body to have mass; the paper's head has none).
HEAD_MASS_FRACTION = 1e-8
#: How many of the latest head poses a plant keeps (:attr:`MujocoPlant.poses`).
POSE_HISTORY = 200_000


@njit(cache=True)
def _stack_state(qpos: FloatArray, qvel: FloatArray, n: int, head_dofs: int, out: FloatArray) -> None:  # pragma: no cover
    """The stack's x = (θ, θ', v, x_o) of MuJoCo's state (module docstring), into ``out``: θ the running sum of chain
    a's hinge angles (Bᵀθ = q), v the head's velocity along its own axis."""
    h = head_dofs
    a = 0.0
    b = 0.0
    for i in range(n):
        a += qpos[h + i]
        b += qvel[h + i]
        out[i] = a
        out[n + i] = b
    if h == 1:
        out[2 * n] = qvel[0]
    else:
        out[2 * n] = math.cos(qpos[2]) * qvel[0] + math.sin(qpos[2]) * qvel[1]
    out[2 * n + 1] = qpos[0]


def _f(x: float) -> str:
    return repr(float(x))


def mjcf(body: FliptailParameters, options: MujocoOptions | None = None, timestep: float = 0.001,
         mirrored: bool = False) -> str:
    """The MJCF of ``body`` in the world ``options`` (module docstring), MuJoCo's RK4 at ``timestep`` s.

    ``mirrored``: chain ``a`` alone on half the head, which a ``slide`` head allows (module docstring, "Mirrored").
    """
    o = options or MujocoOptions()
    if mirrored and o.head != "slide":
        raise ConfigError(f"only a slide head makes chain b chain a's mirror, not head {o.head!r}")
    chains = "a" if mirrored else "ab"
    lo, n = body.l_o, body.n
    inertia = body.m_o * lo**2 / 3.0
    ellipsoid = o.fluid == "ellipsoid"
    geom_size = f"{_f(lo)} {_f(o.link_thickness / 2)} {_f(o.link_width / 2)}"
    fluid_attr = ' fluidshape="ellipsoid"' if ellipsoid else ""

    def chain(tag: str, axis: int) -> str:
        parts = []
        for i in range(n):
            parts.append(
                f'<body name="{tag}{i + 1}" pos="{_f(0.0 if i == 0 else -2 * lo)} 0 0">'
                f'<joint name="{tag}_joint{i + 1}" type="hinge" axis="0 0 {axis}" stiffness="{_f(body.k_o)}"/>'
                f'<inertial pos="{_f(-lo)} 0 0" mass="{_f(body.m_o)}" '
                f'diaginertia="{_f(1e-3 * inertia)} {_f(inertia)} {_f(inertia)}"/>'
                f'<geom name="{tag}_link{i + 1}" type="ellipsoid" pos="{_f(-lo)} 0 0" size="{geom_size}" '
                f'contype="0" conaffinity="0" rgba="{"0.2 0.5 0.9 1" if tag == "a" else "0.9 0.5 0.2 1"}"{fluid_attr}/>'
                + ("" if ellipsoid else f'<site name="{tag}_centre{i + 1}" pos="{_f(-lo)} 0 0"/>'))
        return "".join(parts) + "</body>" * n

    share = len(chains) / 2  # a mirrored chain pushes half the head
    head_mass = share * HEAD_MASS_FRACTION * n * body.m_o
    head_inertia = inertia if o.head == "planar" else share * HEAD_MASS_FRACTION * inertia
    joints = '<joint name="x_o" type="slide" axis="1 0 0"/>'
    if o.head == "planar":
        joints += '<joint name="y_o" type="slide" axis="0 1 0"/><joint name="yaw" type="hinge" axis="0 0 1"/>'
    actuators = "".join(f'<motor name="{t}_motor{i + 1}" joint="{t}_joint{i + 1}"/>' for t in chains for i in range(n))
    if not ellipsoid:  # the water's dampers after the motors
        actuators += "".join(rft_dampers(body, f"{t}_centre{i + 1}") for t in chains for i in range(n))
    water = (f'density="{_f(o.fluid_density)}" viscosity="{_f(o.fluid_viscosity)}"' if ellipsoid
             else 'density="0" viscosity="0"')
    return (
        f'<mujoco model="fliptail n={n} fluid={o.fluid} head={o.head}{" mirrored" if mirrored else ""}">'
        f'<option timestep="{_f(timestep)}" integrator="RK4" gravity="0 0 0" {water}>'
        '<flag contact="disable"/></option>'
        '<visual><global offwidth="1280" offheight="720"/></visual>'
        f'<worldbody><light pos="0 0 1" dir="0 0 -1"/>'
        f'<body name="head">{joints}'
        f'<inertial pos="0 0 0" mass="{_f(head_mass)}" diaginertia="{_f(head_inertia)} {_f(head_inertia)} '
        f'{_f(head_inertia)}"/>'
        f'<geom name="head" type="sphere" size="{_f(0.3 * lo)}" contype="0" conaffinity="0" mass="0"/>'
        + (f'<geom name="head_no_water" type="sphere" size="{_f(share * 1e-6 * lo)}" contype="0" conaffinity="0" mass="0" '
           'rgba="0 0 0 0" fluidshape="ellipsoid" fluidcoef="0 0 0 0 0"/>' if ellipsoid else "") +
        f'{chain("a", -1)}{"" if mirrored else chain("b", 1)}</body></worldbody>'
        f'<actuator>{actuators}</actuator></mujoco>'
    )


def rft_dampers(body: FliptailParameters, site: str) -> str:
    """The ``rft`` water on one link (module docstring) as MJCF: three dampers on the ``site`` at its centre.

    The link's axis e is the site's −x, its normal n the site's y; a ``general`` actuator with zero gain and the
    affine bias ``biasprm = (0, 0, −c)`` exerts −c × its velocity, and a site transmission's velocity is the site's
    velocity along ``gear`` (angular, for a rotational ``gear``): f_t = −μ_t v_t along e, f_n = −μ_n v_n along n, and
    the moment −(μ_n l_o²/3) ω about the joint axis.
    """
    dampers = (("t", "1 0 0 0 0 0", body.mu_t), ("n", "0 1 0 0 0 0", body.mu_n),
               ("r", "0 0 0 0 0 1", body.mu_n * body.l_o**2 / 3.0))
    return "".join(f'<general name="{site}_{k}" site="{site}" group="3" gear="{gear}" gainprm="0" biastype="affine" '
                   f'biasprm="0 0 {_f(-c)}"/>' for k, gear, c in dampers)


_LOG = logging.getLogger("fliptail_sim.mujoco")


def _warn(message: str) -> None:
    """MuJoCo's warnings, to Python's logging (an unstable step is also :attr:`MujocoPlant.unstable_dof`)."""
    _LOG.warning("MuJoCo: %s", message)


def _mujoco() -> Any:
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - mujoco is a dependency (requirements.txt, package.xml)
        raise ConfigError(f"model mujoco needs the mujoco package (pip install mujoco): {exc}") from exc
    if mujoco.get_mju_user_warning() is None:  # MuJoCo's default prints and writes MUJOCO_LOG.TXT into the cwd
        mujoco.set_mju_user_warning(_warn)
    return mujoco


class MujocoPlant:
    """The fliptail as a MuJoCo model (module docstring): a :class:`~fliptail_sim.plant.Plant` on the stack's state."""

    def __init__(self, body: FliptailParameters, options: MujocoOptions | None = None,
                 mirrored: bool | None = None) -> None:
        self.mujoco = mj = _mujoco()
        self.body = body
        self.options = options or MujocoOptions()
        self.n = n = body.n
        #: A slide head simulates chain a alone, chain b being its mirror (module docstring, "Mirrored"), unless
        #: ``mirrored`` is False (both chains, as ``fliptail mjcf`` writes them: the same motion, twice the cost).
        self.mirrored = self.options.head == "slide" if mirrored is None else mirrored
        self.xml = mjcf(body, self.options, mirrored=self.mirrored)
        self.model = mj.MjModel.from_xml_string(self.xml)
        self.data = mj.MjData(self.model)
        self._scratch = mj.MjData(self.model)
        self.head_dofs = 1 if self.options.head == "slide" else 3
        h = self.head_dofs
        self._a = slice(h, h + n)  # chain a's hinges in qpos, qvel, qacc
        self._b = slice(h + n, h + n) if self.mirrored else slice(h + n, h + 2 * n)  # empty when mirrored
        self._last: FloatArray | None = None  # the state this plant returned last
        self._last_bytes = b""  # its bytes: comparing them is ten times cheaper than comparing the arrays
        self._timestep = -1.0  # MuJoCo's timestep as last set
        #: The degree of freedom MuJoCo found unstable (None: never): :meth:`advance` then returns a non-finite state,
        #: which the envelope stops (MuJoCo itself would restart the body from rest and step on).
        self.unstable_dof: int | None = None
        # MuJoCo's "the simulation is unstable" counters, as views (reading .number is then cheap)
        bad = mj.mjtWarning
        self._unstable = tuple(int(b) for b in (bad.mjWARN_BADQPOS, bad.mjWARN_BADQVEL, bad.mjWARN_BADQACC))
        self._warning_numbers = self.data.warning.number  # a view of every warning's counter
        # views of the stepping data the hot path reads (a property access builds a new array each time)
        self._qpos, self._qvel = self.data.qpos, self.data.qvel
        # the motors of each chain (chain b has none when mirrored)
        self._ctrl_a = self.data.ctrl[:n]
        self._ctrl_b = None if self.mirrored else self.data.ctrl[n : 2 * n]
        self._steps = (-1.0, -1.0, 0)  # (duration, step, RK4 steps) of the last call
        #: The head's (x, y, yaw) after every :meth:`advance` (a planar head's drift and turn; the stack's state has
        #: neither).
        self.poses: deque[tuple[float, float, float]] = deque(maxlen=POSE_HISTORY)

    # -- the stack's state and MuJoCo's ---------------------------------------------------
    def _write(self, d: Any, state: FloatArray) -> None:
        n = self.n
        x = np.asarray(state, dtype=float)
        if x.shape != (state_size(n),):
            raise ConfigError(f"a state of the {n}-link body has {state_size(n)} entries (θ, θ', v, x_o), got {x.shape}")
        q = np.diff(x[:n], prepend=0.0)  # hinge angles Bᵀθ
        qd = np.diff(x[n : 2 * n], prepend=0.0)
        d.qpos[:] = 0.0
        d.qvel[:] = 0.0
        d.qpos[0] = x[2 * n + 1]
        d.qvel[0] = x[2 * n]
        d.qpos[self._a] = q
        d.qvel[self._a] = qd
        if not self.mirrored:
            d.qpos[self._b] = q
            d.qvel[self._b] = qd
        d.time = 0.0

    def _heading(self, d: Any) -> tuple[float, float]:
        if self.head_dofs == 1:
            return 1.0, 0.0
        psi = float(d.qpos[2])
        return math.cos(psi), math.sin(psi)

    def _is_last(self, x: FloatArray) -> bool:
        """Whether ``x`` is the state this plant returned last (MuJoCo's full state then continues it)."""
        return self._last is not None and x.tobytes() == self._last_bytes

    def _read(self) -> FloatArray:
        """The stack's state of the stepping data (views cached in ``__init__``: this is the hot path)."""
        n = self.n
        out = np.empty(state_size(n))
        _stack_state(self._qpos, self._qvel, n, self.head_dofs, out)
        return out

    def _set_controls(self, d: Any, tau: FloatArray) -> None:
        t = np.asarray(tau, dtype=float)
        if t.shape != (self.n,):
            raise ConfigError(f"τ of the {self.n}-link body has {self.n} entries, got {t.shape}")
        if d is self.data:  # the hot path: cached views
            self._ctrl_a[:] = t
            if self._ctrl_b is not None:
                self._ctrl_b[:] = t
        else:
            d.ctrl[: self.n] = t  # the motors of chain a, then of chain b (the water's dampers follow: no gain)
            if not self.mirrored:
                d.ctrl[self.n : 2 * self.n] = t

    # -- the Plant protocol -----------------------------------------------------------------
    def advance(self, state: FloatArray, tau: FloatArray, duration: float, step: float) -> FloatArray:
        """The state after ``duration`` s of τ held, in equal MuJoCo RK4 steps ≤ ``step`` (module docstring)."""
        if self._steps[:2] == (duration, step):
            k = self._steps[2]
        else:
            k = rk4_steps(duration, step)
            self._steps = (duration, step, k)
        x = np.asarray(state, dtype=float)
        if k == 0:
            return x.copy()
        d = self.data
        if not self._is_last(x):
            self._write(d, x)
        self._set_controls(d, tau)
        h = duration / k
        if self._timestep != h:
            self.model.opt.timestep = self._timestep = h
        counters = self._warning_numbers.tobytes()
        self.mujoco.mj_step(self.model, d, nstep=k)
        if self._warning_numbers.tobytes() != counters:  # rare: only then look at which warning it was
            was = np.frombuffer(counters, dtype=self._warning_numbers.dtype)
            unstable = [i for i in self._unstable if self._warning_numbers[i] != was[i]]
            if unstable:
                # MuJoCo resets such a state to rest and steps on; the stack's envelope stops a non-finite state
                self.unstable_dof = int(d.warning[unstable[0]].lastinfo)
                self._last = None
                return np.full(state_size(self.n), np.nan)
        self._last = last = self._read()
        self._last_bytes = last.tobytes()
        q = self._qpos
        self.poses.append((q[0], 0.0, 0.0) if self.head_dofs == 1 else (q[0], q[1], q[2]))
        return last.copy()

    def derivative(self, state: FloatArray, tau: FloatArray) -> FloatArray:
        """x' = (θ', θ'', v', v) at ``state`` under τ (MuJoCo's forward dynamics on a scratch copy; a state this plant
        returned last is read with its full MuJoCo state)."""
        n = self.n
        x = np.asarray(state, dtype=float)
        d = self._scratch
        if self._is_last(x):
            d.qpos[:] = self.data.qpos
            d.qvel[:] = self.data.qvel
        else:
            self._write(d, x)
        self._set_controls(d, tau)
        self.mujoco.mj_forward(self.model, d)
        out = np.empty(state_size(n))
        out[:n] = x[n : 2 * n]
        out[n : 2 * n] = np.cumsum(d.qacc[self._a])
        c, s = self._heading(d)
        if self.head_dofs == 1:
            out[2 * n] = d.qacc[0]
        else:  # d/dt (ẋ cos ψ + ẏ sin ψ)
            out[2 * n] = c * d.qacc[0] + s * d.qacc[1] + d.qvel[2] * (c * d.qvel[1] - s * d.qvel[0])
        out[2 * n + 1] = d.qvel[0]
        return out

    # -- what MuJoCo knows beyond the stack's state ---------------------------------------------
    def pose(self) -> tuple[float, float, float]:
        """The head's (x, y, yaw) in the world (m, m, rad) after the last :meth:`advance`."""
        q = self._qpos
        if self.head_dofs == 1:
            return float(q[0]), 0.0, 0.0
        return float(q[0]), float(q[1]), float(q[2])

    def drift(self, steps: int) -> dict[str, float]:
        """The head's lateral drift (m, across its heading at the start) and heading change (deg) over the last
        ``steps`` calls of :meth:`advance`; ConfigError when fewer were made."""
        if not 0 < steps < len(self.poses):
            raise ConfigError(f"the head's drift over {steps} steps needs more than that many steps, "
                              f"{len(self.poses)} were kept")
        x0, y0, yaw0 = self.poses[-1 - steps]
        x1, y1, yaw1 = self.poses[-1]
        lateral = -math.sin(yaw0) * (x1 - x0) + math.cos(yaw0) * (y1 - y0)
        return {"lateral_m": lateral, "heading_change_deg": math.degrees(yaw1 - yaw0)}

    def asymmetry(self) -> float:
        """The largest |q_a − q_b| of the two chains' hinge angles (rad): 0 for the mirror-symmetric gait, and 0 by
        construction for a mirrored plant (a slide head), whose chain b is chain a's mirror."""
        if self.mirrored:
            return 0.0
        return float(np.max(np.abs(self.data.qpos[self._a] - self.data.qpos[self._b])))

    def take_over(self, previous: object) -> None:
        """Continue from ``previous``'s full MuJoCo state (a world that changes during a run): its chain ``b``, its
        head's y and yaw. Nothing is carried from a plant of another kind or layout."""
        if (isinstance(previous, MujocoPlant) and previous.n == self.n and previous.head_dofs == self.head_dofs
                and previous.mirrored == self.mirrored and previous._last is not None):
            self.data.qpos[:] = previous.data.qpos
            self.data.qvel[:] = previous.data.qvel
            self._last = previous._last.copy()
            self._last_bytes = previous._last_bytes
            self.poses = previous.poses
