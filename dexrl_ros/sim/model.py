"""The MuJoCo model of the Allegro hand with BioTac fingertips and the pinched object, built as a
``mujoco.MjSpec`` from :mod:`dexrl_ros.sim.hand_spec` (no model file is read or downloaded).

- 16 hinge joints named ``joint_0.0`` ... ``joint_15.0`` with the published V4 ranges, joint
  damping, armature (reflected rotor inertia) and dry friction (``mujoco.joint_friction``);
- link geoms are capsules with the Allegro link masses (base 11.9 g, proximal 65 g, medial
  35.5 g, distal 9.6 g; thumb 17.6/11.9/38/38.8 g) and inertias computed from the shapes;
- BioTac fingertips: ellipsoids (a ~17 x 29 mm sensor, 10 g) centred on the tip site, soft contact
  (solref: time constant ``mujoco.contact_timeconst`` 0.01 s, damping ratio 1) and friction
  ``object.friction`` (condim 4: sliding + torsional);
- one position actuator per joint (kp, kv, torque limit force_limit);
- contacts: the object collides with the palm and the BioTacs; the BioTacs collide with each
  other; the links collide with nothing (contype/conaffinity bits: in this pinch only the
  fingertips should touch the object, and a link touching it would steal load from the BioTac
  signal), and the palm is explicitly excluded with every finger's first two bodies as well;
- the object is a free box (or cylinder, axis along palm y) of mass ``object.mass``; gravity
  ``object.gravity`` is given in the palm frame, which is the world frame of the model.

Default classes, as mujoco_menagerie's Allegro model has them: ``allegro`` holds what all joints
and actuators share (damping, armature, friction; kp, kv, torque limit), and one class per joint
kind (``base``, ``proximal``, ``medial``, ``distal``, ``thumb_base`` ... ``thumb_distal``) keeps the
joint range and the actuator's ctrlrange together, so they cannot drift apart. Geom classes
``link``, ``biotac`` and ``object`` hold the contact bits and the contact parameters.

Numbers enter the spec rounded as the model's former MJCF text printed them (10 significant
digits for positions and orientations, 6 for ranges and sizes), so the compiled model is
bit-identical to the one the text-built model gave (test/sim/test_model_reference.py).
"""

import numpy as np

from . import hand_spec as hs

LINK_RADIUS = 0.0065
FINGER_MASSES = (0.0119, 0.065, 0.0355, 0.0096)
THUMB_MASSES = (0.0176, 0.0119, 0.038, 0.0388)
BIOTAC_MASS = 0.010
FINGER_BODIES = ("base", "proximal", "medial", "distal")
#: default class of each joint (and its actuator) by position in the chain
FINGER_JOINT_CLASSES = ("base", "proximal", "medial", "distal")
THUMB_JOINT_CLASSES = ("thumb_base", "thumb_proximal", "thumb_medial", "thumb_distal")
#: the joints' friction constraint when they have dry friction: stiff enough that a sticking joint
#: holds under a torque below the friction level (MuJoCo's default 0.02 s lets it creep);
#: without friction the model keeps MuJoCo's defaults
FRICTION_SOLREF = (0.004, 1.0)
FRICTION_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
#: initial object position (palm frame, m); reset re-places it
OBJECT_POS = (0.1, 0.0218, 0.045)


def _r(v, digits=10):
    """Values rounded to ``digits`` significant digits (as the former MJCF text had them)."""
    return [float(f"{float(x):.{digits}g}") for x in np.atleast_1d(v)]


def _r6(v):
    return _r(v, 6)


def _lookat(pos, target, up=(-1.0, 0.0, 0.0)):
    """Camera xyaxes looking from pos at target with 'up' (default: against gravity)."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, up)
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return _r(np.concatenate([x, y]))


def _defaults(spec, cfg):
    """The default classes; returns {name: MjsDefault}."""
    import mujoco

    m = cfg["mujoco"]
    fr = float(cfg["object"]["friction"])
    main = spec.default
    main.geom.contype, main.geom.conaffinity, main.geom.condim = 2, 1, 3
    main.geom.friction = [fr, 0.005, 0.0001]
    main.geom.solref = [0.004, 1.0]
    classes = {}

    allegro = spec.add_default("allegro", main)
    allegro.joint.damping = [float(m["joint_damping"]), 0.0, 0.0]
    allegro.joint.armature = float(m["armature"])
    allegro.joint.frictionloss = float(m["joint_friction"])
    if m["joint_friction"] > 0.0 or m["joint_friction_static"] > 0.0:
        allegro.joint.solref_friction = list(FRICTION_SOLREF)
        allegro.joint.solimp_friction = list(FRICTION_SOLIMP)
    allegro.actuator.set_to_position(kp=float(m["kp"]), kv=float(m["kv"]))
    allegro.actuator.trntype = mujoco.mjtTrn.mjTRN_JOINT
    allegro.actuator.forcerange = [-float(m["force_limit"]), float(m["force_limit"])]
    classes["allegro"] = allegro
    for names, ranges in ((FINGER_JOINT_CLASSES, hs.FINGER_RANGE), (THUMB_JOINT_CLASSES, hs.THUMB_RANGE)):
        for name, (lo, hi) in zip(names, ranges):
            c = spec.add_default(name, allegro)
            c.joint.range = _r6((lo, hi))  # joint range and ctrlrange: one place
            c.actuator.ctrlrange = _r6((lo, hi))
            classes[name] = c

    link = spec.add_default("link", main)
    link.geom.contype, link.geom.conaffinity = 2, 0
    classes["link"] = link
    bt = spec.add_default("biotac", main)
    bt.geom.contype, bt.geom.conaffinity, bt.geom.condim = 4, 5, 4
    bt.geom.friction = [fr, 0.003, 0.0001]
    bt.geom.solref = [float(m["contact_timeconst"]), 1.0]
    bt.geom.solimp = [0.9, 0.95, 0.002, 0.5, 2.0]
    bt.geom.margin = hs.BIOTAC_MARGIN
    bt.geom.rgba = [0.85, 0.72, 0.45, 1.0]
    classes["biotac"] = bt
    obj = spec.add_default("object", main)
    obj.geom.contype, obj.geom.conaffinity, obj.geom.condim = 1, 5, 4
    obj.geom.friction = [fr, 0.003, 0.0001]
    obj.geom.rgba = [0.2, 0.45, 0.85, 1.0]
    classes["object"] = obj
    return classes


def _add_chain(spec, parent, chain, finger, masses, link_lengths, joint_classes, classes, first_geom=None):
    """Nested bodies of one finger; link_lengths[i] = length of body i's geom along its z.
    ``first_geom`` (name, fromto) replaces the first body's geom (the thumb's metacarpal)."""
    import mujoco

    body = parent
    dark = [0.15, 0.15, 0.17, 1.0]
    for i in range(4):
        kw = {} if np.allclose(chain.rot[i], np.eye(3)) else {"quat": _r(hs.mat_to_quat(chain.rot[i]))}
        body = body.add_body(name=f"{finger}_{FINGER_BODIES[i]}", pos=_r(chain.pos[i]), **kw)
        jcls = classes[joint_classes[i]]
        body.add_joint(jcls, name=hs.JOINT_NAMES[chain.joint_ids[i]], type=mujoco.mjtJoint.mjJNT_HINGE,
                       axis=_r(chain.axes[i]))
        name = f"{finger}_{FINGER_BODIES[i]}_geom"
        if i == 0 and first_geom is not None:
            name, fromto = first_geom
            body.add_geom(classes["link"], name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=fromto,
                          size=[LINK_RADIUS, 0, 0], mass=masses[i], rgba=dark)
        elif link_lengths[i] <= 1e-6:
            body.add_geom(classes["link"], name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE,
                          size=[LINK_RADIUS, 0, 0], mass=masses[i], rgba=dark)
        else:
            body.add_geom(classes["link"], name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                          fromto=[0, 0, 0, 0, 0] + _r6(link_lengths[i]), size=[LINK_RADIUS, 0, 0],
                          mass=masses[i], rgba=dark)
    tip = _r(chain.tip)
    body.add_site(name=f"{finger}_tip", pos=tip, size=[0.003, 0.005, 0.005], rgba=[1, 0, 0, 1])
    body.add_geom(classes["biotac"], name=f"{finger}_biotac", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, pos=tip,
                  size=[hs.BIOTAC_RADIUS, hs.BIOTAC_RADIUS, hs.BIOTAC_RADIUS + hs.BIOTAC_HALF_LENGTH],
                  mass=BIOTAC_MASS)


def _object(spec, body, cfg, width, classes):
    import mujoco

    o = cfg["object"]
    if o["shape"] == "box":
        body.add_geom(classes["object"], name="object", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=_r6((o["depth"] / 2, o["length"] / 2, width / 2)), mass=float(o["mass"]))
    else:
        body.add_geom(classes["object"], name="object", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                      size=_r6((width / 2, o["length"] / 2)) + [0.0], quat=[0.707107, 0.707107, 0, 0],
                      mass=float(o["mass"]))


def _scene(spec):
    """Visual settings, assets, light, cameras and the floor (nothing of it touches the physics)."""
    import mujoco

    spec.visual.global_.offwidth = 960
    spec.visual.global_.offheight = 720
    spec.visual.quality.shadowsize = 2048
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[0.55, 0.62, 0.72], rgb2=[0.12, 0.13, 0.16], width=256, height=256)
    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=[0.32, 0.34, 0.37], rgb2=[0.26, 0.28, 0.30], width=256, height=256)
    mat = spec.add_material(name="floor", texrepeat=[8, 8], reflectance=0.05)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    w = spec.worldbody
    w.add_light(pos=[-0.3, 0.3, 0.2], dir=[0.7, -0.6, -0.3], diffuse=[0.7, 0.7, 0.7], castshadow=True)
    for name, pos, target, fovy in (("side", (0.05, 0.42, 0.02), (0.05, 0.0, 0.02), 40),
                                    ("oblique", (0.24, 0.30, -0.12), (0.07, 0.02, 0.03), 38),
                                    ("closeup", (0.16, 0.16, -0.02), (0.1, 0.02, 0.04), 38)):
        cam = w.add_camera(name=name, pos=list(pos), fovy=fovy)
        cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
        cam.alt.xyaxes = _lookat(pos, target)
    floor = w.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, pos=[0.2, 0, 0], size=[0.5, 0.5, 0.01],
                       material="floor", contype=0, conaffinity=0)
    floor.alt.type = mujoco.mjtOrientation.mjORIENTATION_ZAXIS
    floor.alt.zaxis = [-1.0, 0.0, 0.0]


def model_spec(cfg, object_width=None):
    """``mujoco.MjSpec`` of the hand + object for a validated config (object width default
    ``object.width``)."""
    import mujoco

    m = cfg["mujoco"]
    o = cfg["object"]
    w = float(o["width"] if object_width is None else object_width)
    spec = mujoco.MjSpec()
    spec.modelname = "allegro_biotac_pinch"
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    opt = spec.option
    opt.timestep = float(m["timestep"])
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 10.0
    opt.gravity = _r(o["gravity"])
    opt.noslip_iterations = int(m["noslip_iterations"])
    classes = _defaults(spec, cfg)
    _scene(spec)

    palm = spec.worldbody.add_body(name="palm")
    dark = [0.2, 0.2, 0.22, 1.0]
    palm.add_geom(name="palm_geom", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[-0.0093, 0, -0.0475],
                  size=[0.0204, 0.0565, 0.0475], rgba=dark)
    palm.add_geom(name="thumb_mount", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                  fromto=[-0.012, 0.03, -0.035] + _r(hs.THUMB_BASE_POS), size=[0.011, 0, 0],
                  contype=0, conaffinity=0, rgba=dark)
    chains = hs.build_chains()
    L0, L1, L2, _ = hs.FINGER_LINKS
    finger_links = (L0, L1, L2, 0.012)  # distal geom stops where the BioTac starts
    for chain, finger in zip(chains[:3], hs.FINGERS[:3]):
        _add_chain(spec, palm, chain, finger, FINGER_MASSES, finger_links, FINGER_JOINT_CLASSES, classes)
    # metacarpal of the thumb: a capsule from joint 12 to joint 13 (in the thumb base body)
    meta = ("thumb_meta_geom", [0.0, 0.0, 0.0] + _r(hs.THUMB_OFFSETS[0]))
    _add_chain(spec, palm, chains[3], "thumb", THUMB_MASSES, (0.0, 0.0177, 0.0514, 0.02), THUMB_JOINT_CLASSES,
               classes, first_geom=meta)
    obj = spec.worldbody.add_body(name="object", pos=list(OBJECT_POS))
    obj.add_freejoint(name="object_free")
    _object(spec, obj, cfg, w, classes)

    for f in hs.FINGERS:
        for b in FINGER_BODIES[:2]:
            spec.add_exclude(bodyname1="palm", bodyname2=f"{f}_{b}")
    for jn, jcls in zip(hs.JOINT_NAMES, (FINGER_JOINT_CLASSES * 3) + THUMB_JOINT_CLASSES):
        spec.add_actuator(classes[jcls], name=f"act_{jn}", target=jn)
    return spec


def build_model(cfg, object_width=None):
    """Compiled ``mujoco.MjModel`` for the config (object width default ``object.width``)."""
    return model_spec(cfg, object_width).compile()


def model_xml(cfg, object_width=None):
    """MJCF text of the model (for inspection; the model is built from the spec, not from this)."""
    return model_spec(cfg, object_width).to_xml()
