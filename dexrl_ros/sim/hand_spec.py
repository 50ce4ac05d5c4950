"""Kinematic description of the simulated Allegro hand (right hand, V4 dimensions) and a small
numpy forward-kinematics / damped-least-squares IK used by both backends.

Palm frame (all positions reported by the simulator are in this frame, metres):

- origin on the palm's centre line at the height of the finger bases (like the Allegro
  ``base_link`` / ``palm_link``),
- +z along the stretched fingers (distal), +y towards the index finger, +x the palm normal (the
  palm faces +x; positive flexion curls the fingers towards +x).

The same tables build the MuJoCo model (:mod:`dexrl_ros.sim.model`), so the numpy kinematics and
the physics model agree by construction (a test checks it).

Finger dimensions are the published Allegro V4 values (base->proximal 0.0164 m, proximal 0.054 m,
medial 0.0384 m, distal->tip 0.0267 m, finger spacing +-0.0435 m). The Allegro thumb is mounted on
the palm's back and wraps around; its link lengths are the public description's (0.0177, 0.0514,
0.0423 m, metacarpal offset 0.0485 m), while the base pose of the thumb is chosen here so that
the nominal pinch posture (index over thumb, in front of the palm) lies well inside the
thumb's joint ranges.
"""

import math

import numpy as np

# --- names ------------------------------------------------------------------------------------
FINGERS = ("index", "middle", "ring", "thumb")
#: joint names in the Allegro ROS driver convention: index 0-3, middle 4-7, ring 8-11, thumb 12-15
JOINT_NAMES = tuple(f"joint_{i}.0" for i in range(16))

# --- published dimensions ---------------------------------------------------------------------
FINGER_SPACING = 0.0435
FINGER_LINKS = (0.0164, 0.054, 0.0384, 0.0267)  # base->proximal, proximal, medial, distal->tip
FINGER_Y = {"index": FINGER_SPACING, "middle": 0.0, "ring": -FINGER_SPACING}
FINGER_RANGE = ((-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618))
THUMB_RANGE = ((0.263, 1.396), (-0.105, 1.163), (-0.189, 1.644), (-0.162, 1.719))
THUMB_OFFSETS = ((-0.027, 0.005, 0.0399), (0.0, 0.0, 0.0177), (0.0, 0.0, 0.0514))
THUMB_TIP = 0.0423

#: BioTac sensor size (SynTouch BioTac: roughly a human fingertip, ~ 16 mm wide, ~ 25 mm long)
BIOTAC_RADIUS = 0.0085  # capsule radius (m)
BIOTAC_HALF_LENGTH = 0.006  # capsule half length of the cylindrical part (m)
#: the fingertip point reported ("tip site") is the BioTac's centre, at the distal->tip offset


def _quat_to_mat(q):
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _mat_to_quat(R):
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q / np.linalg.norm(q)


def _axis_rot(axis, angle):
    """Rotation matrix for a rotation by ``angle`` about the unit vector ``axis``."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


class Chain:
    """One serial finger chain: 4 revolute joints, fixed body offsets, a tip point.

    ``pos[i]``/``rot[i]`` place body i (the body moved by joint i) in its parent body's frame
    (body -1 is the palm); ``axes[i]`` is joint i's axis in body i's frame; ``tip`` is the tip
    point in the last body's frame.
    """

    def __init__(self, name, pos, rot, axes, ranges, tip, joint_ids):
        self.name = name
        self.pos = [np.asarray(p, float) for p in pos]
        self.rot = [np.asarray(r, float) for r in rot]
        self.axes = [np.asarray(a, float) / np.linalg.norm(a) for a in axes]
        self.ranges = np.asarray(ranges, float)
        self.tip = np.asarray(tip, float)
        self.joint_ids = tuple(joint_ids)

        # plain-float copies for the fast pure-Python kinematics below
        self._pos = [tuple(float(v) for v in p) for p in self.pos]
        self._rot = [None if np.allclose(r, np.eye(3)) else tuple(float(v) for v in r.ravel()) for r in self.rot]
        self._axes = [tuple(float(v) for v in a) for a in self.axes]
        self._tip = tuple(float(v) for v in self.tip)
        # joint axes along a coordinate axis (all of the Allegro's) use a cheaper rotation product
        self._axis_kind = []
        self._axis_sign = []
        for a in self._axes:
            nz = [j for j in range(3) if abs(a[j]) > 1e-12]
            if len(nz) == 1 and abs(abs(a[nz[0]]) - 1.0) < 1e-12:
                self._axis_kind.append(nz[0])
                self._axis_sign.append(1.0 if a[nz[0]] > 0 else -1.0)
            else:
                self._axis_kind.append(-1)
                self._axis_sign.append(1.0)
        self._lo = [float(v) for v in self.ranges[:, 0]]
        self._hi = [float(v) for v in self.ranges[:, 1]]

    def fk(self, q):
        """Tip position (palm frame) for joint angles ``q`` (4,)."""
        return np.array(self._fk(q)[0])

    def fk_jac(self, q):
        """(tip position (3,), positional Jacobian (3, 4), tip rotation (3, 3))."""
        tip, J, R = self._fk(q, jacobian=True)
        return np.array(tip), np.array(J).reshape(4, 3).T.copy(), np.array(R).reshape(3, 3)

    def _fk(self, q, jacobian=False):
        # R is a row-major 3x3 tuple; everything in plain floats (4-joint chains: far faster
        # than numpy on tiny arrays)
        R = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        px = py = pz = 0.0
        points = []
        axes_w = []
        for i in range(4):
            ox, oy, oz = self._pos[i]
            px += R[0] * ox + R[1] * oy + R[2] * oz
            py += R[3] * ox + R[4] * oy + R[5] * oz
            pz += R[6] * ox + R[7] * oy + R[8] * oz
            if self._rot[i] is not None:
                R = _mul(R, self._rot[i])
            ax, ay, az = self._axes[i]
            if jacobian:
                axes_w.append(
                    (R[0] * ax + R[1] * ay + R[2] * az, R[3] * ax + R[4] * ay + R[5] * az,
                     R[6] * ax + R[7] * ay + R[8] * az)
                )
                points.append((px, py, pz))
            k = self._axis_kind[i]
            if k < 0:
                R = _mul(R, _rot_tuple(ax, ay, az, float(q[i])))
            else:
                R = _mul_axis(R, k, self._axis_sign[i] * float(q[i]))
        tx, ty, tz = self._tip
        tip = (
            px + R[0] * tx + R[1] * ty + R[2] * tz,
            py + R[3] * tx + R[4] * ty + R[5] * tz,
            pz + R[6] * tx + R[7] * ty + R[8] * tz,
        )
        if not jacobian:
            return tip, None, R
        J = []
        for (wx, wy, wz), (jx, jy, jz) in zip(axes_w, points):
            rx, ry, rz = tip[0] - jx, tip[1] - jy, tip[2] - jz
            J.extend((wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx))
        return tip, J, R  # J column-major: J[3*i + k] = d tip_k / d q_i

    def clip(self, q):
        return np.clip(q, self.ranges[:, 0], self.ranges[:, 1])

    def ik(self, q0, target, iters=1, damping=0.01, predict=False):
        """Damped least-squares IK: ``iters`` steps from ``q0`` towards tip ``target``.

        dq = J^T (J J^T + damping^2 I)^-1 e, clipped to the joint ranges after every step.
        predict=True also returns the first-order prediction tip + J dq of the final tip
        position (error O(dq^2), saves a forward-kinematics pass).
        """
        q = [float(v) for v in q0]
        gx, gy, gz = float(target[0]), float(target[1]), float(target[2])
        lam2 = damping * damping
        lo, hi = self._lo, self._hi
        for _ in range(iters):
            tip, J, _ = self._fk(q, jacobian=True)
            ex, ey, ez = gx - tip[0], gy - tip[1], gz - tip[2]
            # A = J J^T + lam2 I (symmetric 3x3)
            a00 = a01 = a02 = a11 = a12 = a22 = 0.0
            for i in range(4):
                jx, jy, jz = J[3 * i], J[3 * i + 1], J[3 * i + 2]
                a00 += jx * jx
                a01 += jx * jy
                a02 += jx * jz
                a11 += jy * jy
                a12 += jy * jz
                a22 += jz * jz
            a00 += lam2
            a11 += lam2
            a22 += lam2
            # solve A y = e (explicit inverse of the symmetric 3x3)
            c00 = a11 * a22 - a12 * a12
            c01 = a02 * a12 - a01 * a22
            c02 = a01 * a12 - a02 * a11
            det = a00 * c00 + a01 * c01 + a02 * c02
            c11 = a00 * a22 - a02 * a02
            c12 = a01 * a02 - a00 * a12
            c22 = a00 * a11 - a01 * a01
            yx = (c00 * ex + c01 * ey + c02 * ez) / det
            yy = (c01 * ex + c11 * ey + c12 * ez) / det
            yz = (c02 * ex + c12 * ey + c22 * ez) / det
            q_before = q[:] if predict else None
            for i in range(4):
                v = q[i] + J[3 * i] * yx + J[3 * i + 1] * yy + J[3 * i + 2] * yz
                q[i] = lo[i] if v < lo[i] else (hi[i] if v > hi[i] else v)
        if predict:
            px, py, pz = tip
            for i in range(4):
                dq = q[i] - q_before[i]
                px += J[3 * i] * dq
                py += J[3 * i + 1] * dq
                pz += J[3 * i + 2] * dq
            return np.array(q), np.array([px, py, pz])
        return np.array(q)


def _mul(A, B):
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = A
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = B
    return (
        a0 * b0 + a1 * b3 + a2 * b6,
        a0 * b1 + a1 * b4 + a2 * b7,
        a0 * b2 + a1 * b5 + a2 * b8,
        a3 * b0 + a4 * b3 + a5 * b6,
        a3 * b1 + a4 * b4 + a5 * b7,
        a3 * b2 + a4 * b5 + a5 * b8,
        a6 * b0 + a7 * b3 + a8 * b6,
        a6 * b1 + a7 * b4 + a8 * b7,
        a6 * b2 + a7 * b5 + a8 * b8,
    )


def _mul_axis(R, kind, angle):
    """R @ Rot(e_kind, angle) for a coordinate axis e_kind (0: x, 1: y, 2: z)."""
    c, s = math.cos(angle), math.sin(angle)
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = R
    if kind == 1:
        return (c * r0 - s * r2, r1, s * r0 + c * r2,
                c * r3 - s * r5, r4, s * r3 + c * r5,
                c * r6 - s * r8, r7, s * r6 + c * r8)
    if kind == 0:
        return (r0, c * r1 + s * r2, -s * r1 + c * r2,
                r3, c * r4 + s * r5, -s * r4 + c * r5,
                r6, c * r7 + s * r8, -s * r7 + c * r8)
    return (c * r0 + s * r1, -s * r0 + c * r1, r2,
            c * r3 + s * r4, -s * r3 + c * r4, r5,
            c * r6 + s * r7, -s * r6 + c * r7, r8)


def _rot_tuple(x, y, z, angle):
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return (
        c + x * x * C,
        x * y * C - z * s,
        x * z * C + y * s,
        y * x * C + z * s,
        c + y * y * C,
        y * z * C - x * s,
        z * x * C - y * s,
        z * y * C + x * s,
        c + z * z * C,
    )


def _finger_chain(name, y, first_joint):
    I3 = np.eye(3)
    L0, L1, L2, L3 = FINGER_LINKS
    return Chain(
        name,
        pos=[(0.0, y, 0.0), (0.0, 0.0, L0), (0.0, 0.0, L1), (0.0, 0.0, L2)],
        rot=[I3, I3, I3, I3],
        # joint 0: ab/adduction about the palm normal; joints 1-3 flex about +y (tip -> +x)
        axes=[(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0)],
        ranges=FINGER_RANGE,
        tip=(0.0, 0.0, L3),
        joint_ids=range(first_joint, first_joint + 4),
    )


# Thumb, in its own base frame: joint 12 swings the thumb about -x, joint 13 twists it about its
# long axis z, joints 14/15 flex about y (tip -> +x side, the pad side). The base frame's pose in
# the palm (THUMB_BASE_POS, THUMB_BASE_ROT) is computed below from the nominal pinch posture.
THUMB_AXES = ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0))
#: nominal joint postures of the pinch (well inside the joint ranges, with reach in every direction)
INDEX_PINCH_Q = np.array([0.0, 0.3, 0.75, 0.52])
THUMB_PINCH_Q = np.array([0.9, 0.4, 0.4, 0.4])
THUMB_TILT = 1.0  # rad, see _thumb_base_pose
#: ring finger parked slightly flexed, away from the object
RING_PARK_Q = np.array([0.0, 0.2, 0.2, 0.2])


def _local_thumb_chain():
    I3 = np.eye(3)
    return Chain(
        "thumb",
        pos=[(0.0, 0.0, 0.0)] + list(THUMB_OFFSETS),
        rot=[I3, I3, I3, I3],
        axes=THUMB_AXES,
        ranges=THUMB_RANGE,
        tip=(0.0, 0.0, THUMB_TIP),
        joint_ids=range(12, 16),
    )


def _thumb_base_pose():
    """Place the thumb so that at THUMB_PINCH_Q its tip is PINCH_GAP below the index tip.

    At the nominal pinch (index curled to ~87 % of its reach, so that it can still move both ways)
    the index distal link is horizontal (pointing +x, pad facing -z); the
    thumb comes from below the palm, its distal long axis tilted THUMB_TILT rad from +x towards
    +z, pad normal perpendicular to it (so the thumb touches the object with the rounded front of
    its BioTac, as an Allegro thumb does in a pinch). The thumb tip is placed midway between the
    index and middle fingers in y, so the object is held by three points.
    """
    index = _finger_chain("index", FINGER_Y["index"], 0)
    tip_i = index.fk(INDEX_PINCH_Q)
    local = _local_thumb_chain()
    tip_t, _, R_t = local.fk_jac(THUMB_PINCH_Q)
    n_t = R_t[:, 0]  # thumb pad normal (thumb base frame)
    a_t = R_t[:, 2]  # thumb distal long axis (thumb base frame)
    b = THUMB_TILT
    a_des = np.array([math.cos(b), 0.0, math.sin(b)])
    n_des = np.array([-math.sin(b), 0.0, math.cos(b)])
    B_local = np.column_stack([n_t, a_t, np.cross(n_t, a_t)])
    B_palm = np.column_stack([n_des, a_des, np.cross(n_des, a_des)])
    R_base = B_palm @ B_local.T
    target = np.array([tip_i[0], 0.5 * FINGER_SPACING, tip_i[2] - PINCH_GAP])
    p_base = target - R_base @ tip_t
    return p_base, R_base


#: nominal distance between the index and thumb tip points in the pinch (object 30 mm + pads)
PINCH_GAP = 0.030 + 2 * BIOTAC_RADIUS
THUMB_BASE_POS, THUMB_BASE_ROT = _thumb_base_pose()


def _contact_offset():
    """Tip-point distance minus object width at first contact in the nominal pinch (m).

    Index BioTac (pad facing -z): its radius; thumb BioTac (tilted THUMB_TILT): the support of
    its ellipsoid (semi-axes r, r, r + half length) along +z; plus the 0.5 mm contact margin.
    """
    a = (BIOTAC_RADIUS, BIOTAC_RADIUS, BIOTAC_RADIUS + BIOTAC_HALF_LENGTH)
    axis_z = math.sin(THUMB_TILT)  # z-component of the thumb's long axis
    perp_z = math.cos(THUMB_TILT)
    thumb = math.sqrt((a[2] * axis_z) ** 2 + (a[0] * perp_z) ** 2)
    return BIOTAC_RADIUS + thumb + BIOTAC_MARGIN


BIOTAC_MARGIN = 0.0005
#: dz (= tip distance at dx = 0) at first contact = object width + CONTACT_OFFSET (~ 22 mm)
CONTACT_OFFSET = _contact_offset()


def _thumb_chain():
    I3 = np.eye(3)
    return Chain(
        "thumb",
        pos=[THUMB_BASE_POS] + list(THUMB_OFFSETS),
        rot=[THUMB_BASE_ROT, I3, I3, I3],
        axes=THUMB_AXES,
        ranges=THUMB_RANGE,
        tip=(0.0, 0.0, THUMB_TIP),
        joint_ids=range(12, 16),
    )


def build_chains():
    """The four finger chains in FINGERS order (index, middle, ring, thumb)."""
    return [
        _finger_chain("index", FINGER_Y["index"], 0),
        _finger_chain("middle", FINGER_Y["middle"], 4),
        _finger_chain("ring", FINGER_Y["ring"], 8),
        _thumb_chain(),
    ]


def joint_ranges():
    """(16, 2) joint ranges in JOINT_NAMES order."""
    return np.array(list(FINGER_RANGE) * 3 + list(THUMB_RANGE), float)


def nominal_posture():
    """(16,) joint angles of the nominal pinch (middle mimics index, ring parked)."""
    return np.concatenate([INDEX_PINCH_Q, INDEX_PINCH_Q, RING_PARK_Q, THUMB_PINCH_Q])


def mat_to_quat(R):
    return _mat_to_quat(np.asarray(R, float))


def quat_to_mat(q):
    return _quat_to_mat(np.asarray(q, float))
