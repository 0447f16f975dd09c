"""MJCF of the Unitree Go2, written from its published dimensions and masses.

The model is built for MJX speed: every collision geom is a sphere, the four feet touch only
the floor, two trunk spheres touch only the scene's boxes (walls, furniture), and nothing else
collides (contype/conaffinity bits below). Legs are in Unitree order FR, FL, RR, RL; each leg
has an abduction (hip, x axis), a hip pitch (thigh, y axis) and a knee (calf, y axis) joint,
all driven by position servos with a torque limit. qpos is [x, y, z, qw, qx, qy, qz, 12 joint
angles]; qvel is [world linear velocity (3), body-frame angular velocity (3), 12 joint rates].

Inertia tensors are not among the published facts used here: the trunk's comes from a uniform
box of the trunk's size, each leg link's from a uniform rod of its length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rtnav.envs.scenes.scene_mjcf import SCENE_CONAFFINITY

LEGS = ("FR", "FL", "RR", "RL")
# (x sign, y sign) of each leg's hip in the trunk frame (x forward, y left).
LEG_SIGNS = {"FR": (1, -1), "FL": (1, 1), "RR": (-1, -1), "RL": (-1, 1)}
JOINTS_PER_LEG = ("hip", "thigh", "calf")
JOINT_NAMES = tuple(f"{leg}_{j}" for leg in LEGS for j in JOINTS_PER_LEG)
FOOT_GEOMS = tuple(f"{leg}_foot" for leg in LEGS)
TRUNK = "trunk"
FLOOR = "floor"
NUM_JOINTS = 12
FREE_QPOS = 7  # x, y, z, quaternion
FREE_QVEL = 6

# Contact bits: trunk spheres (contype SCENE_CONAFFINITY) meet scene boxes; feet meet the floor.
FOOT_BIT = 2
TRUNK_BIT = SCENE_CONAFFINITY


@dataclass(frozen=True)
class Go2Spec:
    """Go2 facts (metres, kilograms, radians, N m) and simulation settings."""

    trunk_mass: float = 6.921
    trunk_size: tuple[float, float, float] = (0.3762, 0.0935, 0.114)  # full box extents
    trunk_com: tuple[float, float, float] = (0.021, 0.0, -0.005)  # Unitree's URDF
    hip_mass: float = 0.678
    thigh_mass: float = 1.152
    calf_mass: float = 0.241
    hip_offset: tuple[float, float] = (0.1934, 0.0465)  # |x|, |y| of the hip in the trunk
    thigh_offset: float = 0.0955  # |y| of the thigh joint from the hip
    thigh_length: float = 0.213
    calf_length: float = 0.213
    foot_radius: float = 0.022
    abduction_range: tuple[float, float] = (-1.0472, 1.0472)
    front_thigh_range: tuple[float, float] = (-1.5708, 3.4907)
    rear_thigh_range: tuple[float, float] = (-0.5236, 4.5379)
    knee_range: tuple[float, float] = (-2.7227, -0.83776)
    kp: float = 35.0  # N m / rad, position servo stiffness
    kd: float = 0.5  # N m s / rad, servo damping
    torque_limit: float = 23.7  # abduction and hip pitch
    knee_torque_limit: float = 45.43
    armature: float = 0.01  # kg m^2, reflected rotor inertia per joint
    home: tuple[float, float, float] = (0.0, 0.9, -1.8)  # per leg: abduction, thigh, knee
    trunk_height: float = 0.27  # nominal standing height of the trunk frame
    trunk_spheres: tuple[tuple[float, float], ...] = ((0.12, 0.16), (-0.12, 0.16))  # (x, r)
    foot_friction: float = 0.8
    floor_friction: float = 0.8
    timestep: float = 0.005  # s, physics step
    iterations: int = 1  # solver iterations (Newton); contacts are few
    ls_iterations: int = 5
    max_geom_pairs: int = 8  # broad phase: nearest scene boxes tested per trunk sphere group

    def joint_range(self, leg: str, joint: str) -> tuple[float, float]:
        if joint == "hip":
            return self.abduction_range
        if joint == "calf":
            return self.knee_range
        return self.front_thigh_range if leg.startswith("F") else self.rear_thigh_range

    def torque(self, joint: str) -> float:
        return self.knee_torque_limit if joint == "calf" else self.torque_limit

    @property
    def total_mass(self) -> float:
        return self.trunk_mass + 4 * (self.hip_mass + self.thigh_mass + self.calf_mass)


def home_joints(spec: Go2Spec) -> np.ndarray:
    """[12] joint angles of the home pose, legs in LEGS order."""
    return np.tile(np.asarray(spec.home, np.float64), 4)


def joint_ranges(spec: Go2Spec) -> np.ndarray:
    """[12, 2] (lower, upper) joint limits in radians."""
    return np.asarray([spec.joint_range(leg, j) for leg in LEGS for j in JOINTS_PER_LEG])


def standing_height(spec: Go2Spec) -> float:
    """Trunk-frame height with the feet just touching the floor in the home pose (rigid legs).

    Hip pitch q1 and knee q2 rotate about y; a link pointing down turns backwards for positive
    angles, so the foot sits l1 cos(q1) + l2 cos(q1 + q2) below the hip, plus the foot radius.
    """
    _, q1, q2 = spec.home
    return spec.thigh_length * np.cos(q1) + spec.calf_length * np.cos(q1 + q2) + spec.foot_radius


def _rod(mass: float, length: float, radius: float) -> str:
    """diaginertia of a uniform rod along z about its centre."""
    ixx = mass * (3 * radius**2 + length**2) / 12
    izz = mass * radius**2 / 2
    return f"{ixx:.6g} {ixx:.6g} {izz:.6g}"


def _leg_xml(spec: Go2Spec, leg: str) -> str:
    sx, sy = LEG_SIGNS[leg]
    hx, hy = spec.hip_offset
    l1, l2 = spec.thigh_length, spec.calf_length
    r_hip = _rod(spec.hip_mass, 0.08, 0.046).split()
    # The hip housing is a short cylinder along x; swap the rod's axes onto x.
    hip_inertia = f"{r_hip[2]} {r_hip[0]} {r_hip[0]}"
    lo_h, hi_h = spec.joint_range(leg, "hip")
    lo_t, hi_t = spec.joint_range(leg, "thigh")
    lo_c, hi_c = spec.joint_range(leg, "calf")
    return f"""      <body name="{leg}_hip" pos="{sx * hx} {sy * hy} 0">
        <joint name="{leg}_hip" axis="1 0 0" range="{lo_h} {hi_h}"/>
        <inertial pos="0 {sy * 0.01} 0" mass="{spec.hip_mass}" diaginertia="{hip_inertia}"/>
        <body name="{leg}_thigh" pos="0 {sy * spec.thigh_offset} 0">
          <joint name="{leg}_thigh" axis="0 1 0" range="{lo_t} {hi_t}"/>
          <inertial pos="0 0 {-0.15 * l1:.6g}" mass="{spec.thigh_mass}"
                    diaginertia="{_rod(spec.thigh_mass, l1, 0.03)}"/>
          <geom name="{leg}_thigh_visual" type="capsule" fromto="0 0 0 0 0 {-l1}" size="0.02"
                contype="0" conaffinity="0" group="1" rgba="0.25 0.25 0.28 1"/>
          <body name="{leg}_calf" pos="0 0 {-l1}">
            <joint name="{leg}_calf" axis="0 1 0" range="{lo_c} {hi_c}"/>
            <inertial pos="0 0 {-0.4 * l2:.6g}" mass="{spec.calf_mass}"
                      diaginertia="{_rod(spec.calf_mass, l2, 0.012)}"/>
            <geom name="{leg}_calf_visual" type="capsule" fromto="0 0 0 0 0 {-l2}" size="0.012"
                  contype="0" conaffinity="0" group="1" rgba="0.25 0.25 0.28 1"/>
            <geom name="{leg}_foot" type="sphere" pos="0 0 {-l2}" size="{spec.foot_radius}"
                  contype="{FOOT_BIT}" conaffinity="0" condim="3"
                  friction="{spec.foot_friction} 0.02 0.01" rgba="0.1 0.1 0.1 1"/>
          </body>
        </body>
      </body>"""


def robot_xml(spec: Go2Spec, height: float | None = None) -> str:
    """The <body name="trunk"> element (free joint, trunk, four legs) at the given height."""
    lx, ly, lz = spec.trunk_size
    m = spec.trunk_mass
    inertia = (m * (ly**2 + lz**2) / 12, m * (lx**2 + lz**2) / 12, m * (lx**2 + ly**2) / 12)
    z = standing_height(spec) if height is None else height
    cx, cy, cz = spec.trunk_com
    diag = " ".join(f"{v:.6g}" for v in inertia)
    spheres = "\n".join(
        f'      <geom name="trunk_sphere{i}" type="sphere" pos="{x} 0 0" size="{r}" '
        f'contype="{TRUNK_BIT}" conaffinity="0" condim="1" group="3" rgba="0.9 0.3 0.2 0.2"/>'
        for i, (x, r) in enumerate(spec.trunk_spheres)
    )
    legs = "\n".join(_leg_xml(spec, leg) for leg in LEGS)
    return f"""    <body name="{TRUNK}" pos="0 0 {z:.6g}">
      <freejoint name="root"/>
      <inertial pos="{cx} {cy} {cz}" mass="{m}" diaginertia="{diag}"/>
      <geom name="trunk_visual" type="box" size="{lx / 2} {ly / 2} {lz / 2}" contype="0"
            conaffinity="0" group="1" rgba="0.85 0.85 0.88 1"/>
{spheres}
{legs}
    </body>"""


def floor_xml(spec: Go2Spec) -> str:
    """A floor plane that only the feet touch."""
    return (
        f'    <geom name="{FLOOR}" type="plane" size="0 0 0.05" contype="0" '
        f'conaffinity="{FOOT_BIT}" condim="3" friction="{spec.floor_friction} 0.02 0.01" '
        f'rgba="0.6 0.6 0.6 1"/>'
    )


def option_xml(spec: Go2Spec) -> str:
    """<option> (physics step, pyramidal cone, few solver iterations, no Euler damping) and the
    MJX broad-phase limit."""
    return (
        f'  <option timestep="{spec.timestep}" cone="pyramidal" iterations="{spec.iterations}" '
        f'ls_iterations="{spec.ls_iterations}">\n'
        f'    <flag eulerdamp="disable"/>\n  </option>\n'
        f'  <custom><numeric name="max_geom_pairs" data="{spec.max_geom_pairs}"/></custom>'
    )


def actuator_xml(spec: Go2Spec) -> str:
    """Position servos (kp, kd) with torque limits; ctrl is the joint target in radians."""
    lines = ["  <actuator>"]
    for leg in LEGS:
        for j in JOINTS_PER_LEG:
            lo, hi = spec.joint_range(leg, j)
            t = spec.torque(j)
            lines.append(
                f'    <position name="{leg}_{j}" joint="{leg}_{j}" kp="{spec.kp}" kv="{spec.kd}" '
                f'ctrlrange="{lo} {hi}" forcerange="{-t} {t}"/>'
            )
    lines.append("  </actuator>")
    return "\n".join(lines)


def default_class_xml(spec: Go2Spec) -> str:
    """Joint defaults shared by all twelve joints."""
    return (
        "  <default>\n"
        f'    <joint type="hinge" limited="true" armature="{spec.armature}" damping="0"/>\n'
        '    <position ctrllimited="true" forcelimited="true"/>\n'
        "  </default>"
    )


def world_parts(spec: Go2Spec) -> tuple[str, str, str]:
    """(worldbody fragment, <option> + defaults, tail) for rtnav.envs.world.build_world."""
    body = floor_xml(spec) + "\n" + robot_xml(spec)
    return body, option_xml(spec) + "\n" + default_class_xml(spec), actuator_xml(spec)


def home_qpos(spec: Go2Spec) -> np.ndarray:
    """[19] qpos of the home pose standing at the origin."""
    return np.concatenate(
        [[0.0, 0.0, standing_height(spec), 1.0, 0.0, 0.0, 0.0], home_joints(spec)]
    )


def training_mjcf(spec: Go2Spec | None = None) -> str:
    """A complete model: the Go2 on an infinite floor, with a `home` keyframe."""
    spec = spec or Go2Spec()
    q = " ".join(f"{v:.10g}" for v in home_qpos(spec))
    ctrl = " ".join(f"{v:.6g}" for v in home_joints(spec))
    return "\n".join(
        [
            '<mujoco model="go2">',
            '  <compiler angle="radian"/>',
            option_xml(spec),
            default_class_xml(spec),
            "  <asset>",
            '    <material name="default" rgba="0.8 0.8 0.8 1"/>',
            "  </asset>",
            "  <worldbody>",
            '    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>',
            floor_xml(spec),
            robot_xml(spec),
            "  </worldbody>",
            actuator_xml(spec),
            f'  <keyframe><key name="home" qpos="{q}" ctrl="{ctrl}"/></keyframe>',
            "</mujoco>",
        ]
    )
