"""The paper's two-robot domain (Sec. 5.2-5.3), in MuJoCo, stepped natively on the host.

Two planar arms, each two capsule links on hinges about z with a sphere hand at the tip
and torque motors, stand at the two short ends of a rectangular platform and push a
cube that rests on it. World frame, z up, the platform centred at the origin with its
long side along x; the arms float just above its top, at the cube's height, so that
their links push the cube's sides; they touch the cube and each other, not the platform.
The left arm's shoulder is at (-base_x, 0), the right one's at (base_x, 0); at joint
angles 0 each arm lies alongside its short edge, outside the platform (the left one
along +y, the right one along -y: the scene is symmetric under a half turn about z),
and its shoulder turns it over the platform through negative angles.

Agents: ("left", "right") in the cooperative task ``coop``, ("pusher", "keeper") in
``push_keep``; the first is the left arm in both. Each acts with torques in [-1, 1]^2
(shoulder, elbow), times ``gear``, and observes 21 values (the paper's appendix):

    0-5    upper link: angle, x, y, vx, vy, omega
    6-11   lower link: angle, x, y, vx, vy, omega
    12-13  own hand x, y
    14-15  other hand x, y
    16-20  object x, y, yaw, vx, vy

A link's angle is its world heading (the base's yaw plus the joint angles up to it: a
continuous angle, not wrapped, since the joints are limited); its position and velocity
are those of its midpoint; omega is its angular velocity about z. The object's yaw is
its heading about z, in (-pi, pi]. All are read from the scene's named sensors.

Rewards (the paper's appendix): -0.005 per step, +1.0 instead on the step where the
object falls off the platform (``fell_off``), which ends the episode; episodes last at
most ``max_steps`` steps. In ``coop`` both agents get it; in ``push_keep`` the pusher
gets it and the keeper its negation.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields
from importlib.resources import files
from string import Template
from typing import Literal

from matsm.config import ConfigError

os.environ.setdefault("MUJOCO_GL", "egl")  # read once, when mujoco is imported: headless rendering (envs.render)
try:
    import mujoco
except RuntimeError as err:  # a MUJOCO_GL that names no backend: mujoco refuses to import at all
    raise ConfigError(f"{err}; unset it, or set MUJOCO_GL=egl (headless) or osmesa") from None
import numpy as np  # noqa: E402
from mujoco.batch import Batch  # noqa: E402

from matsm.envs.base import HostEnv  # noqa: E402
from matsm.envs.spec import EnvSpec  # noqa: E402

AGENTS = {"coop": ("left", "right"), "push_keep": ("pusher", "keeper")}
ARMS = ("left", "right")
STEP_REWARD, FALL_REWARD = -0.005, 1.0
UNSIZED = ("task", "max_steps", "frame_skip", "shoulder_slack", "start_angle", "start_margin")  # checked apart
BASE_YAW = (math.pi / 2, -math.pi / 2)  # left, right: each arm alongside its edge at joint angles 0


@dataclass(frozen=True)
class TwoRobotConfig:
    """Every constant of the scene, SI units and radians; the MJCF is generated from it.

    The arms reach 0.6 m, from just outside the short edges to 5 cm past the centre:
    each reaches its own half of the platform, as in the paper's sample (c) of the domain,
    where the object is out of the right arm's reach. A full torque of 1.5 N m against
    0.5 N m s of joint damping gives each joint a terminal speed of 3 rad/s (a quarter turn
    from rest in 0.7 s; the hand at 1.8 m/s with the arm straight, up to about 2.6 m/s with
    the elbow whipping: brisk but physical) and pushes with 2.5-5 N at the hand and links,
    enough to slide the 0.3 kg cube against its 1.2 N of friction. The 0.005 s physics
    step, 4 per env step, gives Unity's default fixed step of 0.02 s per decision: an
    episode of 2000 steps lasts 40 s.
    """

    task: Literal["coop", "push_keep"] = "coop"
    max_steps: int = 2000
    timestep: float = 0.005  # s, one physics step
    frame_skip: int = 4  # physics steps per env step
    table_half: tuple[float, float] = (0.5, 0.3)  # m, the platform's half sizes along x and y
    table_height: float = 0.4  # m, of its top above the floor
    object_half: float = 0.05  # m, half the cube's side
    object_mass: float = 0.3  # kg
    friction: float = 0.4  # sliding friction of every contact (MuJoCo takes the larger of the two geoms')
    link_lengths: tuple[float, float] = (0.3, 0.3)  # m, upper and lower link
    link_radius: float = 0.02  # m, of the capsules
    link_masses: tuple[float, float] = (0.4, 0.3)  # kg
    hand_radius: float = 0.025  # m
    hand_mass: float = 0.05  # kg
    base_gap: float = 0.05  # m, from a short edge to the shoulder outside it
    gear: float = 1.5  # N m of torque at action 1
    damping: float = 0.5  # N m s / rad, every arm joint
    shoulder_slack: float = 0.25  # rad the shoulder turns past the poses alongside the edges
    elbow_limit: float = 2.6  # rad either way, so that the hand never folds onto the upper link
    start_angle: float = 0.1  # rad, joint angles at reset are uniform in +-start_angle
    start_margin: float = 0.15  # m, between the object's centre at reset and the platform's edges

    def __post_init__(self):
        if self.task not in AGENTS:
            raise ValueError(f"unknown task {self.task!r}: use coop or push_keep")
        if self.max_steps < 1 or self.frame_skip < 1:
            raise ValueError(f"max_steps and frame_skip must be >= 1, got {self.max_steps} and {self.frame_skip}")
        bad = []
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name not in UNSIZED and not (np.shape(v) in ((), (2,)) and np.all(np.greater(v, 0))):
                bad.append(f"{f.name}={v}")
        if bad:
            raise ValueError(f"sizes, masses, gains and times must be positive numbers or pairs, got {', '.join(bad)}")
        if not (0 <= self.start_angle <= min(self.shoulder_slack, self.elbow_limit) and self.elbow_limit < math.pi):
            raise ValueError(f"need 0 <= start_angle ({self.start_angle}) <= shoulder_slack ({self.shoulder_slack}) "
                             f"and elbow_limit ({self.elbow_limit}) < pi")
        if not self.object_half * math.sqrt(2) <= self.start_margin < min(self.table_half):
            raise ValueError(f"start_margin ({self.start_margin}) must keep the whole cube on the platform: "
                             f"between {self.object_half * math.sqrt(2):.3f} and {min(self.table_half)}")

    @property
    def dt(self) -> float:
        """Seconds per env step."""
        return self.timestep * self.frame_skip


def scene_xml(config: TwoRobotConfig = TwoRobotConfig()) -> str:
    """The scene's MJCF: the package's template filled in from the config.

    Args:
        config: the scene's constants.

    Returns:
        The MJCF, as a string.
    """
    c = config
    template = files("matsm.envs").joinpath("assets/two_robot.xml").read_text()
    upper, lower = c.link_lengths
    values = dict(timestep=c.timestep, friction=c.friction, damping=c.damping, gear=c.gear,
                  link_radius=c.link_radius, table_hx=c.table_half[0], table_hy=c.table_half[1],
                  platform_z=c.table_height / 2, platform_hz=c.table_height / 2,
                  arm_z=c.table_height + c.object_half, object_half=c.object_half, object_mass=c.object_mass,
                  base_x=c.table_half[0] + c.base_gap, left_yaw=BASE_YAW[0], right_yaw=BASE_YAW[1],
                  shoulder_low=-math.pi - c.shoulder_slack, shoulder_high=c.shoulder_slack,
                  elbow_limit=c.elbow_limit, upper=upper, lower=lower, upper_mid=upper / 2, lower_mid=lower / 2,
                  upper_mass=c.link_masses[0], lower_mass=c.link_masses[1], hand_radius=c.hand_radius,
                  hand_mass=c.hand_mass)
    return Template(template).substitute({k: repr(float(v)) for k, v in values.items()})


def build_model(config: TwoRobotConfig = TwoRobotConfig()) -> mujoco.MjModel:
    """The scene's MuJoCo model, compiled from ``scene_xml``.

    Args:
        config: the scene's constants.

    Returns:
        The ``mujoco.MjModel``.
    """
    return mujoco.MjModel.from_xml_string(scene_xml(config))


def hand_speed_bound(model: mujoco.MjModel, config: TwoRobotConfig) -> float:
    """An upper bound on a hand's speed, m/s, from the energy that its motors can give its arm.

    With torques |tau_i| <= gear and damping b, the arm's kinetic energy E = w^T M w / 2
    grows only while sum_i (gear |w_i| - b w_i^2) > 0, i.e. for joint velocities w = rho u
    (u a unit vector) with rho < gear (|u_1| + |u_2|) / b. Starting at rest, E therefore
    never exceeds the largest w^T M w / 2 over those w and every elbow angle (the arm's
    inertia M depends on the elbow alone), and a hand speed |J w| at energy E is at most
    sqrt(2 E max eig(J M^-1 J^T)). Joint limits and damping only take energy out; only a hit
    by the other arm or the object can put some in, which the tests cover with random-torque
    episodes. The arms are mirror images, so the left one stands for both.

    Args:
        model: the scene's model (``build_model(config)``).
        config: its constants (``gear``, ``damping``, ``elbow_limit``).

    Returns:
        The bound, m/s.
    """
    data, dofs = mujoco.MjData(model), [model.joint(f"left_{j}").dofadr[0] for j in ("shoulder", "elbow")]
    angle = np.linspace(0, 2 * np.pi, 1441)
    u = np.stack([np.cos(angle), np.sin(angle)], -1)
    w = u * (config.gear / config.damping * np.abs(u).sum(-1))[:, None]
    energy, mobility = 0.0, 0.0
    for elbow in np.linspace(-config.elbow_limit, config.elbow_limit, 201):
        data.qpos[model.joint("left_elbow").qposadr[0]] = elbow
        mujoco.mj_forward(model, data)
        full, jac = np.zeros((model.nv, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_fullM(model, data, full)
        mujoco.mj_jacSite(model, data, jac, None, model.site("left_hand").id)
        inertia, j = full[np.ix_(dofs, dofs)], jac[:2, dofs]
        energy = max(energy, 0.5 * np.einsum("ti,ij,tj->t", w, inertia, w).max())
        mobility = max(mobility, np.linalg.eigvalsh(j @ np.linalg.solve(inertia, j.T)).max())
    return float(np.sqrt(2 * energy * mobility))


def spec(config: TwoRobotConfig, model: mujoco.MjModel | None = None) -> EnvSpec:
    """The domain's spec: 21 model features per agent, none offset (the platform's edges are
    fixed in the world), the own hand as the position, and ``hand_speed_bound`` per step.

    Args:
        config: the scene's constants (its ``task`` names the agents).
        model: its model; None: built from ``config``.

    Returns:
        The ``EnvSpec``.
    """
    step = hand_speed_bound(model or build_model(config), config) * config.dt
    return EnvSpec(agents=AGENTS[config.task], obs_dim=21, action_dim=2, model_features=21, offset_features=(),
                   position=(12, 13), max_step=(step, step))


def fell_off(object_pos, config: TwoRobotConfig = TwoRobotConfig()) -> np.ndarray:
    """Whether the object is off the platform, from its centre [..., 3]: below the
    platform's top, or outside its rectangle in x or y.

    Args:
        object_pos: the object's centre [..., 3], m.
        config: the platform's size and height.

    Returns:
        Booleans [...], numpy.
    """
    p = np.asarray(object_pos)
    hx, hy = config.table_half
    return (p[..., 2] < config.table_height) | (np.abs(p[..., 0]) > hx) | (np.abs(p[..., 1]) > hy)


@dataclass(frozen=True)
class PushCost:
    """The planning cost of both tasks per step, from agent 0's and agent 1's features
    [T, 21] (ours: the paper's reward, -0.005 per step and +1 at the fall, has no gradient
    before the fall). The object's distance from falling off: its centre's distance to the
    platform's nearest edge, 0 once past it (the mean of both agents' predictions of it);
    plus ``reach`` times the mean distance from the pushers' hands to it, so that a plan
    that does not yet move the object still has a gradient towards it. Summed over a plan,
    a sooner fall costs less. ``pushers``: the agents whose hands count (both in ``coop``,
    the pusher in ``push_keep``, where the keeper plays against this cost)."""

    table_half: tuple[float, float] = (0.5, 0.3)
    reach: float = 0.0
    pushers: tuple[int, ...] = (0, 1)

    @classmethod
    def of(cls, config: TwoRobotConfig, reach: float = 0.0) -> PushCost:
        """The cost of a config's task: its platform, and as pushers both agents in ``coop``, the
        pusher in ``push_keep``.

        Args:
            config: the scene's constants.
            reach: the weight of the pushers' hands' mean distance to the object.

        Returns:
            The ``PushCost``.
        """
        return cls(config.table_half, reach, (0, 1) if config.task == "coop" else (0,))

    def __call__(self, first, second):
        """The cost per step of a plan.

        Args:
            first: agent 0's features [T, 21].
            second: agent 1's features [T, 21].

        Returns:
            The costs [T].
        """
        import jax.numpy as jnp

        both = (first, second)
        obj = (first[:, 16:18] + second[:, 16:18]) / 2
        cost = jnp.maximum(jnp.min(jnp.asarray(self.table_half) - jnp.abs(obj), -1), 0.0)
        if self.reach:
            gap = [jnp.sqrt(jnp.sum(jnp.square(both[a][:, 12:14] - obj), -1) + 1e-8) for a in self.pushers]
            cost = cost + self.reach * sum(gap) / len(gap)
        return cost


def yaw(quat) -> np.ndarray:
    """Heading about z of unit quaternions [..., 4] (w, x, y, z), in (-pi, pi].

    Args:
        quat: the quaternions [..., 4], (w, x, y, z).

    Returns:
        The headings [...], radians.
    """
    w, x, y, z = np.moveaxis(np.asarray(quat), -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class TwoRobot:
    """``scenes`` independent two-robot scenes, stepped together on ``nthread`` threads
    (None: all CPUs) by ``mujoco.batch.Batch``; results do not depend on the thread count.

    A scene's n-th episode starts from ``numpy.random.default_rng([seed, scene, n])``:
    the object uniformly on the platform (``start_margin`` from its edges) with a uniform
    yaw, the joint angles uniform in +-``start_angle``, everything at rest. ``step``
    returns ``dones``; a scene that is done keeps its physics going until the caller
    resets it (``reset(dones)``); ``fell`` says which ended because the object fell (and not
    only because of the time limit). ``state`` and ``set_state`` save and restore everything
    that the following steps and resets depend on (MuJoCo's integration state, the clocks).
    """

    STATE = ("qpos", "qvel", "qacc_warmstart", "time", "ctrl")  # mjSTATE_INTEGRATION, less what is unused

    def __init__(self, config: TwoRobotConfig = TwoRobotConfig(), scenes: int = 1, seed: int = 0,
                 nthread: int | None = None):
        if scenes < 1:
            raise ValueError(f"scenes must be >= 1, got {scenes}")
        self.config, self.scenes, self.seed = config, scenes, seed
        self.model = build_model(config)
        self.batch = Batch(self.model, scenes, nthread=nthread or 0)
        self.qpos, self.ctrl = self.batch.bind("qpos"), self.batch.bind("ctrl")
        self.sensordata = self.batch.bind("sensordata")
        m = self.model
        self.object_adr = m.joint("object").qposadr[0]
        # in the actuators' order: left (shoulder, elbow), right (shoulder, elbow)
        self.arm_adr = np.array([m.joint(f"{a}_{j}").qposadr[0] for a in ARMS for j in ("shoulder", "elbow")])
        self.layout = self.sensor_layout()
        self.object_pos_idx = m.sensor_adr[m.sensor("object_pos").id] + np.arange(3)
        self.spec = spec(config, m)
        self.t = np.zeros(scenes, np.int64)  # env steps into each scene's episode
        self.episodes = np.zeros(scenes, np.int64)  # episodes each scene has started
        self.fell = np.zeros(scenes, bool)
        self.reset()

    @property
    def agents(self) -> tuple[str, str]:
        return AGENTS[self.config.task]

    def sensor_layout(self) -> np.ndarray:
        """[2, 21] indices into sensordata of each agent's observation; the angles (0, 6)
        point at the joint angles and the object's yaw (18) at its quaternion's w, all
        turned into angles in ``obs``.

        Returns:
            The indices, int [2, 21].
        """
        m = self.model

        def at(name, k=0):
            return m.sensor_adr[m.sensor(name).id] + k

        rows = []
        for me, other in (ARMS, ARMS[::-1]):
            links = [[at(f"{me}_{j}"), at(f"{me}_{link}_pos"), at(f"{me}_{link}_pos", 1), at(f"{me}_{link}_vel"),
                      at(f"{me}_{link}_vel", 1), at(f"{me}_{link}_angvel", 2)]
                     for link, j in (("upper", "shoulder"), ("lower", "elbow"))]
            rows.append([*links[0], *links[1], at(f"{me}_hand_pos"), at(f"{me}_hand_pos", 1), at(f"{other}_hand_pos"),
                         at(f"{other}_hand_pos", 1), at("object_pos"), at("object_pos", 1), at("object_quat"),
                         at("object_vel"), at("object_vel", 1)])
        return np.array(rows)

    def obs(self) -> np.ndarray:
        """Every scene's observations: [B, 2, 21], the layout of the module's docstring.

        Returns:
            The observations [B, 2, 21], numpy, agents in ``agents``' order.
        """
        s = self.sensordata
        o = s[:, self.layout]
        o[..., 0] += np.array(BASE_YAW)  # the shoulder angle -> the upper link's heading
        o[..., 6] += o[..., 0]  # the elbow angle -> the lower link's heading
        q = self.layout[0, 18]
        o[..., 18] = yaw(s[:, q:q + 4])[:, None]
        return o

    def reset(self, mask=None) -> np.ndarray:
        """Start new episodes in the scenes of ``mask`` [B] (all if None).

        Args:
            mask: booleans [B]; None: every scene.

        Returns:
            Every scene's observations [B, 2, 21] (``obs``).
        """
        ids = np.arange(self.scenes) if mask is None else np.flatnonzero(mask)
        if not len(ids):
            return self.obs()
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        c, (hx, hy) = self.config, self.config.table_half
        for i in ids:
            rng = np.random.default_rng([self.seed, int(i), int(self.episodes[i])])
            x, y = rng.uniform(-1, 1, 2) * (hx - c.start_margin, hy - c.start_margin)
            heading = rng.uniform(-np.pi, np.pi)
            self.qpos[i, self.object_adr:self.object_adr + 7] = [x, y, c.table_height + c.object_half,
                                                                 np.cos(heading / 2), 0, 0, np.sin(heading / 2)]
            self.qpos[i, self.arm_adr] = rng.uniform(-c.start_angle, c.start_angle, 4)
        self.ctrl[ids] = 0
        self.batch.forward(ids, stage=mujoco.mjtStage.mjSTAGE_VEL)  # the sensors, at the new state
        self.episodes[ids] += 1
        self.t[ids] = 0
        return self.obs()

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step every scene ``frame_skip`` physics steps.

        Args:
            actions: the torques [B, 2, 2] (per scene and agent: shoulder, elbow), clipped to [-1, 1].

        Returns:
            The observations [B, 2, 21], rewards [B, 2] and dones [B] (the object fell, or
            ``max_steps`` reached).
        """
        self.ctrl[:] = np.clip(np.asarray(actions, np.float64), -1, 1).reshape(self.scenes, 4)
        # stage VEL: the sensors describe the state after the last substep, not before it
        self.batch.step(nstep=self.config.frame_skip, stage=mujoco.mjtStage.mjSTAGE_VEL)
        self.t += 1
        self.fell = fell = fell_off(self.sensordata[:, self.object_pos_idx], self.config)
        reward = np.where(fell, FALL_REWARD, STEP_REWARD)
        sign = (1.0, 1.0) if self.config.task == "coop" else (1.0, -1.0)
        return self.obs(), reward[:, None] * np.array(sign), fell | (self.t >= self.config.max_steps)

    def state(self) -> dict:
        """Copies of the scenes' state: restoring it (``set_state``) continues them bit for bit.

        Returns:
            A dict of numpy copies: MuJoCo's ``STATE`` arrays, and the clocks ``t``, ``episodes`` and ``fell``.
        """
        return {**{k: self.batch.bind(k).copy() for k in self.STATE}, "t": self.t.copy(),
                "episodes": self.episodes.copy(), "fell": self.fell.copy()}

    def set_state(self, state: dict) -> None:
        """Restore a saved state: the following steps and resets continue from it bit for bit.

        Args:
            state: a dict from ``state``.
        """
        for k in self.STATE:
            self.batch.bind(k)[:] = state[k]
        self.t[:], self.episodes[:], self.fell[:] = state["t"], state["episodes"], state["fell"]
        self.batch.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)  # the sensors, as after a step


class TwoRobotHost(HostEnv):
    """One scene as a ``matsm.envs.base.HostEnv``: ``host_episode`` runs planners in it.
    The physics is deterministic, so ``step`` ignores its key; the last rewards and done
    are kept in ``rewards`` and ``done`` (which ends ``host_episode``), the episode's
    returns in ``returns``, and every state's qpos in ``trace`` (for ``matsm.envs.render``).
    Nothing resets it: an object that fell lies on the floor for the rest of the run."""

    def __init__(self, config: TwoRobotConfig = TwoRobotConfig(), seed: int = 0):
        self.config, self.env = config, TwoRobot(config, scenes=1, seed=seed, nthread=1)
        self.num_agents, self.max_steps, self.spec = 2, config.max_steps, self.env.spec
        self._obs, self.rewards, self.returns, self.done = self.env.obs(), np.zeros(2), np.zeros(2), False
        self.trace = [self.env.qpos[0].copy()]

    def observe(self) -> np.ndarray:
        """Both agents' current observations.

        Returns:
            The observations [2, 21], numpy.
        """
        return self._obs[0]

    def step(self, actions, key=None) -> None:
        """One step of the scene; sets ``rewards`` [2] and ``done``, adds to ``returns`` and appends
        the qpos to ``trace``.

        Args:
            actions: the torques [2, 2] (per agent: shoulder, elbow), clipped to [-1, 1].
            key: unused (the physics is deterministic).
        """
        obs, rewards, dones = self.env.step(np.asarray(actions)[None])
        self._obs, self.rewards, self.done = obs, rewards[0], bool(dones[0])
        self.returns = self.returns + self.rewards
        self.trace.append(self.env.qpos[0].copy())

    def restart_clock(self) -> None:
        """Make the current state the episode's first: the scene's step count and ``returns`` back to 0."""
        self.env.t[:] = 0
        self.returns = np.zeros(2)
