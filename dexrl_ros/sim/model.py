"""The MuJoCo model of the Allegro hand with BioTac fingertips and the pinched object, generated
as MJCF text from :mod:`dexrl_ros.sim.hand_spec` (no model file is read or downloaded).

- 16 hinge joints named ``joint_0.0`` ... ``joint_15.0`` with the published V4 ranges, joint
  damping and armature (reflected rotor inertia);
- link geoms are capsules with the Allegro link masses (base 11.9 g, proximal 65 g, medial
  35.5 g, distal 9.6 g; thumb 17.6/11.9/38/38.8 g) and inertias computed from the shapes;
- BioTac fingertips: capsules of radius BIOTAC_RADIUS and half length BIOTAC_HALF_LENGTH (a
  ~17 x 29 mm sensor, 10 g) centred on the tip site, soft contact (solref 0.01) and friction
  ``object.friction`` (condim 4: sliding + torsional);
- one position actuator per joint (kp, kv, torque limit force_limit, ctrlrange = joint range);
- contacts: the object collides with the palm and the BioTacs; the BioTacs collide with each
  other; the links collide with nothing (contype/conaffinity bits: in this pinch only the
  fingertips should touch the object, and a link touching it would steal load from the BioTac
  signal), and the palm is explicitly excluded with every finger's first two bodies as well;
- the object is a free box (or cylinder, axis along palm y) of mass ``object.mass``; gravity
  ``object.gravity`` is given in the palm frame, which is the world frame of the model.
"""

import numpy as np

from . import hand_spec as hs

LINK_RADIUS = 0.0065
FINGER_MASSES = (0.0119, 0.065, 0.0355, 0.0096)
THUMB_MASSES = (0.0176, 0.0119, 0.038, 0.0388)
BIOTAC_MASS = 0.010
FINGER_BODIES = ("base", "proximal", "medial", "distal")


def _f(v):
    return " ".join(f"{float(x):.10g}" for x in np.atleast_1d(v))


def _link_geom(name, length, mass, rgba="0.15 0.15 0.17 1"):
    if length <= 1e-6:
        return f'<geom name="{name}" class="link" type="sphere" size="{LINK_RADIUS}" mass="{mass}" rgba="{rgba}"/>'
    return (
        f'<geom name="{name}" class="link" type="capsule" fromto="0 0 0 0 0 {length:.6g}" '
        f'size="{LINK_RADIUS}" mass="{mass}" rgba="{rgba}"/>'
    )


def _chain_xml(chain, finger, masses, link_lengths):
    """Nested bodies of one finger; link_lengths[i] = length of body i's geom along its z."""
    names = [f"{finger}_{b}" for b in FINGER_BODIES]
    xml_open = []
    for i in range(4):
        quat = "" if np.allclose(chain.rot[i], np.eye(3)) else f' quat="{_f(hs.mat_to_quat(chain.rot[i]))}"'
        lo, hi = chain.ranges[i]
        jn = hs.JOINT_NAMES[chain.joint_ids[i]]
        body = (
            f'<body name="{names[i]}" pos="{_f(chain.pos[i])}"{quat}>'
            f'<joint name="{jn}" axis="{_f(chain.axes[i])}" range="{lo:.6g} {hi:.6g}"/>'
            + _link_geom(f"{names[i]}_geom", link_lengths[i], masses[i])
        )
        xml_open.append(body)
    tip = (
        f'<site name="{finger}_tip" pos="{_f(chain.tip)}" size="0.003" rgba="1 0 0 1"/>'
        f'<geom name="{finger}_biotac" class="biotac" type="ellipsoid" pos="{_f(chain.tip)}" '
        f'size="{hs.BIOTAC_RADIUS} {hs.BIOTAC_RADIUS} {hs.BIOTAC_RADIUS + hs.BIOTAC_HALF_LENGTH}" mass="{BIOTAC_MASS}"/>'
    )
    return "".join(xml_open) + tip + "</body>" * 4


def _lookat(pos, target, up=(-1.0, 0.0, 0.0)):
    """MJCF camera xyaxes looking from pos at target with 'up' (default: against gravity)."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, up)
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return _f(np.concatenate([x, y]))


def model_xml(cfg, object_width=None):
    """MJCF text of the hand + object for a validated config."""
    m = cfg["mujoco"]
    o = cfg["object"]
    w = float(o["width"] if object_width is None else object_width)
    chains = hs.build_chains()
    L0, L1, L2, L3 = hs.FINGER_LINKS
    finger_links = (L0, L1, L2, 0.012)  # distal geom stops where the BioTac starts
    parts = []
    for chain, finger in zip(chains[:3], hs.FINGERS[:3]):
        parts.append(_chain_xml(chain, finger, FINGER_MASSES, finger_links))
    thumb = chains[3]
    thumb_links = (0.0, 0.0177, 0.0514, 0.02)
    thumb_xml = _chain_xml(thumb, "thumb", THUMB_MASSES, thumb_links)
    # metacarpal of the thumb: a capsule from joint 12 to joint 13 (in the thumb base body)
    meta = _f(np.concatenate([np.zeros(3), hs.THUMB_OFFSETS[0]]))
    thumb_xml = thumb_xml.replace(
        '<geom name="thumb_base_geom" class="link" type="sphere"',
        f'<geom name="thumb_meta_geom" class="link" type="capsule" fromto="{meta}"',
        1,
    )
    parts.append(thumb_xml)
    if o["shape"] == "box":
        obj_geom = (
            f'<geom name="object" type="box" size="{o["depth"] / 2:.6g} {o["length"] / 2:.6g} {w / 2:.6g}" '
            f'mass="{o["mass"]}" class="object"/>'
        )
    else:
        obj_geom = (
            f'<geom name="object" type="cylinder" size="{w / 2:.6g} {o["length"] / 2:.6g}" quat="0.707107 0.707107 0 0" '
            f'mass="{o["mass"]}" class="object"/>'
        )
    fr = float(o["friction"])
    excludes = "".join(
        f'<exclude body1="palm" body2="{f}_{b}"/>' for f in hs.FINGERS for b in FINGER_BODIES[:2]
    )
    actuators = "".join(
        f'<position name="act_{jn}" joint="{jn}" kp="{m["kp"]}" kv="{m["kv"]}" '
        f'forcerange="{-m["force_limit"]} {m["force_limit"]}" ctrlrange="{lo:.6g} {hi:.6g}"/>'
        for jn, (lo, hi) in zip(hs.JOINT_NAMES, hs.joint_ranges())
    )
    return f"""<mujoco model="allegro_biotac_pinch">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{m['timestep']}" integrator="implicitfast" cone="elliptic" impratio="10" gravity="{_f(o['gravity'])}"/>
  <visual>
    <global offwidth="960" offheight="720"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.62 0.72" rgb2="0.12 0.13 0.16" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.34 0.37" rgb2="0.26 0.28 0.30" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.05"/>
  </asset>
  <default>
    <joint damping="{m['joint_damping']}" armature="{m['armature']}"/>
    <geom contype="2" conaffinity="1" condim="3" friction="{fr} 0.005 0.0001" solref="0.004 1"/>
    <default class="link"><geom contype="2" conaffinity="0"/></default>
    <default class="biotac">
      <geom contype="4" conaffinity="5" condim="4" friction="{fr} 0.003 0.0001" solref="0.01 1"
            solimp="0.9 0.95 0.002" margin="{hs.BIOTAC_MARGIN}" rgba="0.85 0.72 0.45 1"/>
    </default>
    <default class="object">
      <geom contype="1" conaffinity="5" condim="4" friction="{fr} 0.003 0.0001" rgba="0.2 0.45 0.85 1"/>
    </default>
  </default>
  <worldbody>
    <light pos="-0.3 0.3 0.2" dir="0.7 -0.6 -0.3" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <camera name="side" pos="0.05 0.42 0.02" xyaxes="{_lookat((0.05, 0.42, 0.02), (0.05, 0.0, 0.02))}" fovy="40"/>
    <camera name="oblique" pos="0.24 0.30 -0.12" xyaxes="{_lookat((0.24, 0.30, -0.12), (0.07, 0.02, 0.03))}" fovy="38"/>
    <camera name="closeup" pos="0.16 0.16 -0.02" xyaxes="{_lookat((0.16, 0.16, -0.02), (0.1, 0.02, 0.04))}" fovy="38"/>
    <geom name="floor" type="plane" pos="0.2 0 0" zaxis="-1 0 0" size="0.5 0.5 0.01" material="floor" contype="0" conaffinity="0"/>
    <body name="palm">
      <geom name="palm_geom" type="box" pos="-0.0093 0 -0.0475" size="0.0204 0.0565 0.0475" rgba="0.2 0.2 0.22 1"/>
      <geom name="thumb_mount" type="capsule" fromto="-0.012 0.03 -0.035 {_f(hs.THUMB_BASE_POS)}" size="0.011"
            contype="0" conaffinity="0" rgba="0.2 0.2 0.22 1"/>
      {''.join(parts)}
    </body>
    <body name="object" pos="0.1 0.0218 0.045">
      <freejoint name="object_free"/>
      {obj_geom}
    </body>
  </worldbody>
  <contact>{excludes}</contact>
  <actuator>{actuators}</actuator>
</mujoco>
"""


def build_model(cfg, object_width=None):
    """Compiled ``mujoco.MjModel`` for the config (object width default ``object.width``)."""
    import mujoco

    return mujoco.MjModel.from_xml_string(model_xml(cfg, object_width))
