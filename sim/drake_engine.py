"""A second physics engine for the harness: BRUCE in Drake's MultibodyPlant.

The plant is parsed from the same MJCF (``sim/assets/bruce.xml``) and then made to agree
with the compiled MuJoCo model in code, where Drake's MJCF parser ignores or reads
differently: every body's spatial inertia, joint damping and armature are set from the
``mujoco.MjModel`` (so a payload or CoM shift applied to it reaches Drake too), the collision
filters are declared pair by pair from MuJoCo's contype / conaffinity and parent-child rules
(the parser does not implement them), and the sphere-foot contact gets a point-contact
stiffness and dissipation chosen so that the robot stands as it does in MuJoCo.

:class:`DrakeEngine` implements :class:`sim.engine.Engine`: its ``model`` is the compiled
MuJoCo model (the layout of every array, the actuators' gains, bias and force range as
``configure`` and ``apply_variation`` set them, read into the plant at ``reset``), its ``data``
a :class:`DrakeData` (:class:`sim.engine.EngineData`, filled from Drake's state). Each step evaluates
MuJoCo's actuator law ``tau = gain ctrl + b0 + b1 q + b2 qdot``, clamped at the force range
(the leg PD law and the +-10.5 Nm clamp, the arms' servos), from the state at the start of
the step, and holds it through the 1 kHz step, as MuJoCo's Euler integrator does.

Not modelled (MuJoCo has them): joint friction loss (0.01 Nm per joint), torsional and
rolling friction of the contacts (the model's values are tiny), MuJoCo's soft-contact law.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, fields

import mujoco
import numpy as np

from sim.controller import Controller
from sim.physics import SENSOR_FAULT_FIELDS, PhysicsVariation, apply_variation
from sim.robot import FOOT_POINTS, MODEL_FILE, RobotIndex, load_model, reset_to_nominal, set_leg_actuation
from sim.terrain import Terrain

SUPPORTED_VARIATIONS = frozenset({
    "payload_kg", "com_shift_x_m", "motor_strength", "torque_limit_factor", "armature_kgm2", "action_latency_s",
    "sensor_latency_s", "sensor_noise_scale", "timestep_s", "wind_force_x_n", "wind_force_y_n", "gust_amplitude",
    "gust_period_s", "friction",
})
"""PhysicsVariation fields the Drake engine simulates (the others are refused)."""
TERRAIN_FIELDS = frozenset({"slope_deg", "side_slope_deg", "roughness_m", "roughness_wavelength_m", "step_m",
                            "step_distance_m", "terrain_seed"})
"""PhysicsVariation fields of the terrain: the Drake engine simulates the flat floor only."""


@dataclass(frozen=True)
class DrakeContact:
    """Point contact of every collision geometry in the Drake plant (SAP-family discrete solver)."""

    stiffness_n_per_m: float = 15000.0
    """Point-contact stiffness of a foot sphere on the floor [N/m]. Chosen so that a standing
    robot's foot spheres sink as far as in MuJoCo's soft contact (solref 0.02 s, damping ratio 1):
    there each sphere carries 8-15 N at 0.6-0.9 mm (measured; tests/test_drake_engine.py)."""
    dissipation_s_per_m: float = 20.0
    """Hunt-Crossley dissipation d [s/m]: the normal force is k x (1 + d xdot), a damping
    k d x that grows with the penetration x. MuJoCo's contact (damping ratio 1) is critically
    damped; at a standing sphere's penetration x0 = 0.76 mm with a quarter of the robot's mass
    m = 1.16 kg on it, critical damping 2 sqrt(k m) = k d x0 gives d = 2 sqrt(m / k) / x0 = 23 s/m.
    (At 0.02 s/m the feet bounced and mpc fell in 1.6 s.)"""
    friction: float = 1.0
    """Coulomb friction coefficient (static = dynamic), as the MJCF's sliding friction."""
    approximation: str = "lagged"
    """Drake's discrete contact approximation: lagged, sap, similar or tamsi."""
    stiction_tolerance_mps: float = 1e-4
    """Slip speed below which Drake's regularized friction counts as sticking [m/s]."""

    def __post_init__(self):
        for name in ("stiffness_n_per_m", "friction", "stiction_tolerance_mps"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DrakeContact.{name} must be positive, got {getattr(self, name)}")
        if self.dissipation_s_per_m < 0:
            raise ValueError(f"DrakeContact.dissipation_s_per_m must be >= 0, got {self.dissipation_s_per_m}")
        if self.approximation not in ("lagged", "sap", "similar", "tamsi"):
            raise ValueError(f"DrakeContact.approximation must be lagged, sap, similar or tamsi, got {self.approximation!r}")


def engine_identity(contact: DrakeContact | None = None) -> dict:
    """The engine's part of a trial's identity: name, Drake's version, the contact parameters."""
    from dataclasses import asdict
    from importlib.metadata import PackageNotFoundError, version

    try:
        drake_version = version("drake")
    except PackageNotFoundError:  # a pydrake built from source
        drake_version = "unknown"
    return {"name": DrakeEngine.name, "version": drake_version, "contact": asdict(contact or DrakeContact())}


def check_supported(variation: PhysicsVariation) -> None:
    """Raise ValueError, in one line, for a physics variation the Drake engine does not simulate."""
    nominal = PhysicsVariation()
    unsupported = sorted(f.name for f in fields(variation)
                         if f.name not in SUPPORTED_VARIATIONS | TERRAIN_FIELDS | SENSOR_FAULT_FIELDS
                         and getattr(variation, f.name) != getattr(nominal, f.name))
    if not variation.terrain.is_flat:
        unsupported.append("terrain (the drake engine simulates the flat floor only)")
    if unsupported:
        raise ValueError(f"the drake engine does not simulate the physics variation {', '.join(unsupported)} "
                         f"(it supports {', '.join(sorted(SUPPORTED_VARIATIONS))}); run it with --engine mujoco")


def floor_contact_geoms(model: mujoco.MjModel, index: RobotIndex) -> tuple[str, ...]:
    """The non-foot geoms whose floor contacts the model's fall sensors count (``index.sens_floor_contact``,
    one value each), in the sensors' order, read from the sensors (geom1 floor, geom2 the link)."""
    names = []
    for s in range(model.nsensor):
        if index.sens_floor_contact.start <= model.sensor_adr[s] < index.sens_floor_contact.stop:
            if model.sensor_dim[s] != 1 or model.sensor_reftype[s] != mujoco.mjtObj.mjOBJ_GEOM:
                raise ValueError(f"sensor {model.sensor(s).name!r}: expected a 1-value contact sensor with geom2")
            names.append(model.geom(model.sensor_refid[s]).name)
    return tuple(names)


def mujoco_collision_pairs(model: mujoco.MjModel) -> set[frozenset[str]]:
    """Geom name pairs MuJoCo's broad phase may collide: different, non-adjacent bodies (the
    parent filter does not apply to the world body) whose contype / conaffinity bits match."""
    pairs = set()
    for a in range(model.ngeom):
        for b in range(a + 1, model.ngeom):
            ba, bb = int(model.geom_bodyid[a]), int(model.geom_bodyid[b])
            if ba == bb:
                continue
            if ba and bb and (model.body_parentid[ba] == bb or model.body_parentid[bb] == ba):
                continue
            if (model.geom_contype[a] & model.geom_conaffinity[b]) or (model.geom_contype[b] & model.geom_conaffinity[a]):
                pairs.add(frozenset((model.geom(a).name, model.geom(b).name)))
    return pairs


class DrakeData:
    """:class:`sim.engine.EngineData` of the Drake engine, in MuJoCo's layout."""

    def __init__(self, model: mujoco.MjModel):
        self.time = 0.0
        self.qpos = model.qpos0.copy()
        self.qvel = np.zeros(model.nv)
        self.qacc = np.zeros(model.nv)
        self.ctrl = np.zeros(model.nu)
        self.xfrc_applied = np.zeros((model.nbody, 6))
        self.sensordata = np.full(model.nsensordata, np.nan)  # only the sensors the engine fills are finite
        self.actuator_force = np.zeros(model.nu)


@dataclass
class _Maps:
    """Index maps between Drake's state and MuJoCo's qpos / qvel (joints matched by name)."""

    q_hinge_mj: np.ndarray  # MuJoCo qpos addresses of the hinges
    q_hinge_dk: np.ndarray  # their Drake position indices
    v_hinge_mj: np.ndarray
    v_hinge_dk: np.ndarray

    # Drake's quaternion floating joint: q = (qw, qx, qy, qz, x, y, z), v = (w world, v_Bo world)
    dk_quat = slice(0, 4)
    dk_pos = slice(4, 7)
    dk_angvel = slice(0, 3)
    dk_linvel = slice(3, 6)


class DrakeEngine:
    """BRUCE in a Drake MultibodyPlant (:class:`sim.engine.Engine`)."""

    name = "drake"
    extra_cpu_s_per_sim_s = 0.7
    """Drake's point-contact step with the harness's Python around it: 0.44-0.7 ms per 1 ms step
    more than MuJoCo, measured on this 2-core machine, 2026-12-17."""
    check_variation = staticmethod(check_supported)
    identity = staticmethod(engine_identity)

    def __init__(self, timestep_s: float = 0.001, terrain=None, contact: DrakeContact | None = None):
        self.terrain = terrain or Terrain()
        if not self.terrain.is_flat:
            raise ValueError("the drake engine simulates the flat floor only; run terrain with --engine mujoco")
        self.contact = contact or DrakeContact()
        self.model = load_model(timestep_s)
        self.index = RobotIndex.of(self.model)
        self.data = DrakeData(self.model)
        self._mj_data = mujoco.MjData(self.model)  # for the nominal pose and the MuJoCo-side quantities
        with _drake_warnings_silenced():
            self._build()
        self._sync_parameters()

    # ----- construction -------------------------------------------------------------------------
    def _build(self) -> None:
        from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, ProximityProperties, Role, RoleAssign
        from pydrake.multibody.parsing import Parser
        from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
        from pydrake.systems.framework import DiagramBuilder

        m, c = self.model, self.contact
        builder = DiagramBuilder()
        config = MultibodyPlantConfig(time_step=float(m.opt.timestep), contact_model="point",
                                      discrete_contact_approximation=c.approximation,
                                      stiction_tolerance=c.stiction_tolerance_mps, use_sampled_output_ports=False)
        plant, scene_graph = AddMultibodyPlant(config, builder)
        Parser(plant).AddModels(str(MODEL_FILE))
        # Armature: Drake's reflected inertia of a joint actuator (gear ratio 1); the parser gave
        # the arms' position actuators one, the legs' general actuators it skipped.
        self._actuators = {}
        have = {plant.get_joint_actuator(a).joint().name(): plant.get_joint_actuator(a)
                for a in plant.GetJointActuatorIndices()}
        for j in range(1, m.njnt):
            name = m.joint(j).name
            act = have.get(name) or plant.AddJointActuator(f"armature_{name}", plant.GetJointByName(name), math.inf)
            self._actuators[name] = act
        plant.Finalize()

        inspector = scene_graph.model_inspector()
        self._geom = {}
        for gid in inspector.GetAllGeometryIds(Role.kProximity):
            self._geom[inspector.GetName(gid).split("::")[-1]] = gid
        missing = {m.geom(g).name for g in range(m.ngeom)} - set(self._geom)
        if missing:
            raise ValueError(f"Drake's plant lacks collision geometry {', '.join(sorted(missing))}")
        for name, gid in self._geom.items():
            props = ProximityProperties()
            props.AddProperty("material", "coulomb_friction", CoulombFriction(c.friction, c.friction))
            # both sides of a pair 2 k: Drake combines k1 k2 / (k1 + k2) = k
            props.AddProperty("material", "point_contact_stiffness", 2.0 * float(c.stiffness_n_per_m))
            props.AddProperty("material", "hunt_crossley_dissipation", float(c.dissipation_s_per_m))
            scene_graph.AssignRole(plant.get_source_id(), gid, props, RoleAssign.kReplace)
        allowed = mujoco_collision_pairs(m)
        names = sorted(self._geom)
        declaration = CollisionFilterDeclaration()
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                pair = GeometrySet([self._geom[a]]), GeometrySet([self._geom[b]])
                if frozenset((a, b)) in allowed:
                    declaration.AllowBetween(*pair)
                else:
                    declaration.ExcludeBetween(*pair)
        scene_graph.collision_filter_manager().Apply(declaration)

        self.diagram = builder.Build()
        self.plant, self.scene_graph = plant, scene_graph
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        self._tau_port = plant.get_applied_generalized_force_input_port()
        self._tau_port.FixValue(self.plant_context, np.zeros(plant.num_velocities()))
        self._force_port = plant.get_applied_spatial_force_input_port()
        self._force_port.FixValue(self.plant_context, [])
        if plant.num_actuators():
            plant.get_actuation_input_port().FixValue(self.plant_context, np.zeros(plant.num_actuators()))
        self._pushing = False
        self._maps = self._make_maps()
        joint_of_actuator = m.actuator_trnid[:, 0]
        if len(set(joint_of_actuator)) != m.nu or (m.actuator_trntype != mujoco.mjtTrn.mjTRN_JOINT).any():
            raise ValueError("the drake engine expects one actuator per joint, each on a joint")
        if not m.actuator_forcelimited.all():
            raise ValueError("the drake engine expects every actuator force-limited (the model's 10.5 Nm clamp)")
        self._act_qpos = m.jnt_qposadr[joint_of_actuator]
        self._act_dof = m.jnt_dofadr[joint_of_actuator]
        dof_dk = dict(zip(self._maps.v_hinge_mj, self._maps.v_hinge_dk))
        self._act_dof_dk = np.array([dof_dk[v] for v in self._act_dof])
        self._base = plant.GetBodyByName(m.body(self.index.base_body).name)
        self._bodies = {b: plant.GetBodyByName(m.body(b).name) for b in range(1, m.nbody)}
        self._foot_of_geom = {self._geom[n]: i for i, n in enumerate(FOOT_POINTS)}
        self._floor_gid = self._geom[m.geom(self.index.floor_geom).name]
        self._floor_slot = {self._geom[n]: i for i, n in enumerate(floor_contact_geoms(m, self.index))}
        self._check_layout()

    def _make_maps(self) -> _Maps:
        m, plant = self.model, self.plant
        q_mj, q_dk, v_mj, v_dk = [], [], [], []
        for j in range(1, m.njnt):
            joint = plant.GetJointByName(m.joint(j).name)
            q_mj.append(m.jnt_qposadr[j]); q_dk.append(joint.position_start())
            v_mj.append(m.jnt_dofadr[j]); v_dk.append(joint.velocity_start())
        base = plant.GetJointByName(m.body(self.index.base_body).name)  # the parser names the free joint by its body
        if base.position_start() != 0 or base.velocity_start() != 0 or base.type_name() != "quaternion_floating":
            raise ValueError("Drake's plant: expected the base's quaternion floating joint first")
        return _Maps(np.array(q_mj), np.array(q_dk), np.array(v_mj), np.array(v_dk))

    def _check_layout(self) -> None:
        m, plant = self.model, self.plant
        if plant.num_positions() != m.nq or plant.num_velocities() != m.nv:
            raise ValueError(f"Drake's plant has {plant.num_positions()} positions / {plant.num_velocities()} "
                             f"velocities, MuJoCo's model {m.nq} / {m.nv}")

    # ----- MuJoCo layout <-> Drake state -------------------------------------------------------
    def drake_state(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """Drake's [q; v] of a MuJoCo (qpos, qvel)."""
        mp, idx = self._maps, self.index
        q = np.empty(self.model.nq)
        v = np.empty(self.model.nv)
        quat = np.asarray(qpos[idx.base_quat], dtype=float)
        q[mp.dk_quat] = quat
        q[mp.dk_pos] = qpos[idx.base_pos]
        q[mp.q_hinge_dk] = qpos[mp.q_hinge_mj]
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat / np.linalg.norm(quat))
        v[mp.dk_angvel] = rot.reshape(3, 3) @ qvel[idx.base_angvel]  # body -> world
        v[mp.dk_linvel] = qvel[idx.base_linvel]
        v[mp.v_hinge_dk] = qvel[mp.v_hinge_mj]
        return np.concatenate([q, v])

    def mujoco_state(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """MuJoCo's (qpos, qvel) of a Drake [q; v]."""
        mp, idx, m = self._maps, self.index, self.model
        q, v = x[:m.nq], x[m.nq:]
        qpos, qvel = np.empty(m.nq), np.empty(m.nv)
        quat = q[mp.dk_quat]
        qpos[idx.base_quat] = quat
        qpos[idx.base_pos] = q[mp.dk_pos]
        qpos[mp.q_hinge_mj] = q[mp.q_hinge_dk]
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat / math.sqrt(quat @ quat))
        qvel[idx.base_angvel] = rot.reshape(3, 3).T @ v[mp.dk_angvel]  # world -> body
        qvel[idx.base_linvel] = v[mp.dk_linvel]
        qvel[mp.v_hinge_mj] = v[mp.v_hinge_dk]
        return qpos, qvel

    # ----- parameters from the MuJoCo model ------------------------------------------------------
    def _sync_parameters(self) -> None:
        """Every body's inertia, the joints' damping and armature from ``self.model`` (as the
        actuation mode and a physics variation left it)."""
        from pydrake.multibody.tree import RotationalInertia, SpatialInertia

        m, ctx = self.model, self.plant_context
        for b, body in self._bodies.items():
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, m.body_iquat[b])
            rot = rot.reshape(3, 3)
            inertia = rot @ np.diag(m.body_inertia[b]) @ rot.T
            spatial = SpatialInertia.MakeFromCentralInertia(
                float(m.body_mass[b]), m.body_ipos[b].copy(),
                RotationalInertia(inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]))
            body.SetSpatialInertiaInBodyFrame(ctx, spatial)
        for j in range(1, m.njnt):
            name, dof = m.joint(j).name, int(m.jnt_dofadr[j])
            self.plant.GetJointByName(name).SetDamping(ctx, float(m.dof_damping[dof]))
            act = self._actuators[name]
            act.SetGearRatio(ctx, 1.0)
            act.SetRotorInertia(ctx, float(m.dof_armature[dof]))

    # ----- the harness's interface ---------------------------------------------------------------
    def configure(self, controller: Controller) -> None:
        set_leg_actuation(self.model, controller.command_mode, controller.kp, controller.kd, self.index)

    def apply_variation(self, variation: PhysicsVariation) -> None:
        """Onto ``model`` (:func:`sim.physics.apply_variation`), read into the plant at :meth:`reset`."""
        check_supported(variation)
        apply_variation(self.model, variation, self.index)

    @staticmethod
    def check_installed() -> None:
        try:
            import pydrake  # noqa: F401
        except ImportError:
            raise ImportError("needs Drake's Python package: pip install -e \".[test,ray]\" installs it") from None

    @staticmethod
    def describe() -> str:
        ident = engine_identity()
        contact = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in ident["contact"].items())
        return (f"Physics engine: Drake {ident['version']} (`sim/drake_engine.py`: the same MJCF, actuator law, "
                f"sensors and metrics; point contact: {contact}).")

    def reset(self, rng: np.random.Generator | None = None, joint_noise_rad: float = 0.0) -> None:
        """The nominal pose at rest (as ``sim.robot.reset_to_nominal``), the model's parameters synced."""
        m, d, md = self.model, self.data, self._mj_data
        reset_to_nominal(m, md, self.index)
        if joint_noise_rad > 0 and rng is not None:
            md.qpos[self.index.leg_qpos] += rng.uniform(-joint_noise_rad, joint_noise_rad, 10)
        self._sync_parameters()
        self._set_friction()
        d.time = 0.0
        d.qpos[:], d.qvel[:] = md.qpos, md.qvel
        d.ctrl[:] = md.ctrl
        d.xfrc_applied[:] = 0.0
        d.qacc[:] = 0.0
        d.sensordata[:] = np.nan
        self._write_state()
        d.actuator_force[:] = self.actuator_force()
        self._sense()  # as MuJoCo's reset (mj_forward): the first observation sees the feet touching

    def _set_friction(self) -> None:
        """A friction variation (``apply_variation`` wrote it into the MuJoCo floor geom) onto every Drake geom."""
        from pydrake.geometry import Role
        from pydrake.multibody.plant import CoulombFriction

        mu = float(self.model.geom_friction[self.index.floor_geom, 0])
        if getattr(self, "_friction_now", self.contact.friction) == mu:
            return
        sg_context = self.scene_graph.GetMyMutableContextFromRoot(self.context)
        inspector = self.scene_graph.model_inspector()
        from pydrake.geometry import RoleAssign
        for gid in self._geom.values():
            props = inspector.GetProximityProperties(gid)
            props.UpdateProperty("material", "coulomb_friction", CoulombFriction(mu, mu))
            self.scene_graph.AssignRole(sg_context, self.plant.get_source_id(), gid, props, RoleAssign.kReplace)
        self._friction_now = mu

    def add_base_velocity(self, dv_world_mps: np.ndarray) -> None:
        """Add (3,) to the base's linear velocity (world), in the plant's state too."""
        self.data.qvel[self.index.base_linvel] += dv_world_mps
        self._write_state()

    def _write_state(self) -> None:
        self.context.SetTime(self.data.time)
        self.plant.SetPositionsAndVelocities(self.plant_context, self.drake_state(self.data.qpos, self.data.qvel))

    def actuator_force(self) -> np.ndarray:
        """MuJoCo's actuator law at the current state: gain ctrl + b0 + b1 q + b2 qdot, clamped
        at the force range (every actuator of this model is force-limited), (nu,)."""
        m, d = self.model, self.data
        gain, bias = m.actuator_gainprm, m.actuator_biasprm
        force = gain[:, 0] * d.ctrl + bias[:, 0] + bias[:, 1] * d.qpos[self._act_qpos] + bias[:, 2] * d.qvel[self._act_dof]
        return np.clip(force, m.actuator_forcerange[:, 0], m.actuator_forcerange[:, 1])

    def step(self) -> None:
        """One physics step: the actuators' torques and the external wrench held over it."""
        from pydrake.multibody.math import SpatialForce
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce

        m, d, plant, ctx = self.model, self.data, self.plant, self.plant_context
        force = self.actuator_force()
        d.actuator_force[:] = force
        tau = np.zeros(m.nv)
        tau[self._act_dof_dk] = force * m.actuator_gear[:, 0]
        self._tau_port.FixValue(ctx, tau)
        wrench = d.xfrc_applied
        if wrench.any() or self._pushing:
            applied = []
            for b in np.flatnonzero(wrench.any(axis=1)):
                f = ExternallyAppliedSpatialForce()
                f.body_index = self._bodies[int(b)].index()
                f.p_BoBq_B = m.body_ipos[b].copy()  # xfrc_applied acts at the body's CoM, in world axes
                f.F_Bq_W = SpatialForce(wrench[b, 3:].copy(), wrench[b, :3].copy())
                applied.append(f)
            self._force_port.FixValue(ctx, applied)
            self._pushing = bool(applied)
        x_next = plant.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector().value().copy()
        self._sense()
        quat = x_next[self._maps.dk_quat]
        x_next[self._maps.dk_quat] = quat / math.sqrt(quat @ quat)  # as MuJoCo normalizes after integrating
        qvel_before = d.qvel.copy()
        d.qpos[:], d.qvel[:] = self.mujoco_state(x_next)
        d.qacc[:] = (d.qvel - qvel_before) / m.opt.timestep
        d.time += m.opt.timestep
        self.context.SetTime(d.time)
        plant.SetPositionsAndVelocities(ctx, x_next)

    def _sense(self) -> None:
        """The sensors the harness reads, from the state at the start of the step and the
        contact forces of the step (as MuJoCo's sensordata after mj_step)."""
        m, d, idx = self.model, self.data, self.index
        s = d.sensordata
        s[idx.sens_tau] = d.actuator_force[idx.leg_act]
        s[idx.sens_qd] = d.qvel[idx.leg_dof]
        touch = np.zeros(4)
        floor = np.zeros(len(self._floor_slot))
        results = self.plant.get_contact_results_output_port().Eval(self.plant_context)
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            pair = info.point_pair()
            for gid, other in ((pair.id_A, pair.id_B), (pair.id_B, pair.id_A)):
                foot = self._foot_of_geom.get(gid)
                if foot is not None:
                    touch[foot] += abs(float(np.dot(info.contact_force(), pair.nhat_BA_W)))
                if other == self._floor_gid and gid in self._floor_slot:
                    floor[self._floor_slot[gid]] += 1
        s[idx.sens_touch] = touch
        s[idx.sens_floor_contact] = floor

    def contact_force_sum_n(self) -> np.ndarray:
        """Sum of every contact force on the robot at the current state (world frame, N)."""
        results = self.plant.get_contact_results_output_port().Eval(self.plant_context)
        total = np.zeros(3)
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            sign = 1.0 if info.bodyB_index() != self.plant.world_body().index() else -1.0
            total += sign * info.contact_force()
        return total

    def get_state(self) -> np.ndarray:
        """A snapshot: time, qpos, qvel, ctrl, xfrc_applied, sensordata and Drake's own [q; v]
        (so that a continued episode steps from exactly the same state)."""
        d = self.data
        return np.concatenate([[d.time], d.qpos, d.qvel, d.ctrl, d.xfrc_applied.ravel(), d.sensordata,
                               self.plant.GetPositionsAndVelocities(self.plant_context)])

    def set_state(self, state: np.ndarray) -> None:
        m, d = self.model, self.data
        parts = [1, m.nq, m.nv, m.nu, d.xfrc_applied.size, m.nsensordata, m.nq + m.nv]
        if len(state) != sum(parts):
            raise ValueError(f"a drake snapshot has {sum(parts)} values, got {len(state)} (a MuJoCo snapshot?)")
        time, qpos, qvel, ctrl, xfrc, sens, x = np.split(np.asarray(state, dtype=float), np.cumsum(parts)[:-1])
        d.time = float(time[0])
        d.qpos[:], d.qvel[:], d.ctrl[:], d.sensordata[:] = qpos, qvel, ctrl, sens
        d.xfrc_applied[:] = xfrc.reshape(d.xfrc_applied.shape)
        self.context.SetTime(d.time)
        self.plant.SetPositionsAndVelocities(self.plant_context, x)


class _DropHalfSpaceNote:
    """A logging filter: Drake notes at the first contact query that the floor (a half space)
    takes no deformable contact; this model has no deformable bodies."""

    def filter(self, record) -> bool:
        return "half spaces are not currently supported for deformable contact" not in record.getMessage()


def _install_log_filter() -> None:
    import logging

    log = logging.getLogger("drake")
    if not any(isinstance(f, _DropHalfSpaceNote) for f in log.filters):
        log.addFilter(_DropHalfSpaceNote())


_install_log_filter()


@contextmanager
def _drake_warnings_silenced():
    """Drake's warnings while the plant is built: what its MJCF parser ignores (handled in code,
    or listed in the module docstring) and that a half space takes no deformable contact."""
    import logging

    log = logging.getLogger("drake")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)
