"""The learner's bookkeeping around :class:`dexrl_ros.learning.iteration.PolicyIteration`, as
plain Python (no ROS): shared by the learner node (live) and ``dexrl learn`` (offline), so that
the same episodes in the same order give the same policy.

Batching rule: episodes are added whole, in the order they finished; as soon as at least
``samples_per_iteration`` new transitions are in, one policy-iteration step runs (LSTD on all data
through the incremental sums, AC-REPS on the new batch). Each episode is identified by a key (its
bag path, or its episode id) and is used at most once, also across restarts.

Which samples AC-REPS sees (``reps_samples``): ``current`` (default) -- not those drawn from
another policy of this session: a transition whose policy id is one of this session's
(``<run_id>/it<k>``; a learner node's fresh session gets a run id of its own,
:func:`unique_run_id`) but not the one in force (a fleet's stragglers: episodes a hand finished
under the previous policy after the learner had iterated) joins LSTD's sums only and does not
count towards ``samples_per_iteration``; AC-REPS's q (eq 2.19) is then the current policy.
Policy ids of an earlier session made from the same configured run id (``<run_base>-<suffix>/it<k>``:
a learner started afresh while the collectors' histories still hold its predecessor's episodes)
are older policies too. Transitions of unknown provenance -- no policy id, or one of another run
(a data set learned offline, a bag recorded by other software) -- count as current, as before. ``all``: every new
sample counts.

Checkpoints are written atomically after every iteration (a temporary file in the same folder,
flushed to disk, then renamed over the old one): a crash leaves the previous checkpoint or the
new one, never half a file. They hold the PolicyIteration state (A_hat, b_hat, policy, counters,
random state) plus the keys of the episodes used and the samples not yet iterated on.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import re
from pathlib import Path

import numpy as np

from dexrl_ros.fileio import write_atomic
from dexrl_ros.learning.config import learner_config
from dexrl_ros.learning.iteration import PolicyIteration

TRANSITION_KEYS = ("s", "a", "r", "s_next", "a_next", "terminal")
_FORMAT = "dexrl_ros.learner_checkpoint/1"


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used (unreadable, truncated, of another format)."""


class EpisodeConflict(ValueError):
    """An episode key used before arrives with other content (two hands under one name?)."""


class IterationFailed(ValueError):
    """The policy-iteration step an episode completed raised: the episode is not used and the
    session is as it was before it (nothing of it was kept)."""


#: an honest executor clips its actions to the learner's action bounds (GaussianPolicy.sample,
#: .mean): a value beyond a bound by more than this fraction of the range is not one of its actions
ACTION_TOLERANCE = 1e-6
#: the task's states are normalised and clipped to the feature grid's box (dexrl_ros.sim.task.
#: task_state: [0, 1]^3 = state_lower..state_upper); a state more than this many box widths outside
#: it is no state of the task (its features are ~0 there: the row would be learned as noise)
STATE_MARGIN = 1.0


def check_ranges(config: dict, transitions: dict, what: str) -> None:
    """Raise ValueError naming the field, the row and the value when an action (a, a_next) lies
    outside the learner's action bounds (tolerance :data:`ACTION_TOLERANCE` of the range) or a
    state (s, s_next) more than :data:`STATE_MARGIN` box widths outside the feature grid's box.
    ``what`` names the data (``transitions of <key>``). Rewards are not bounded here: what a
    reward can be depends on the hands' task settings (sim.yaml), which the learner does not read."""
    for names, side, margin, why in ((("a", "a_next"), "action", ACTION_TOLERANCE,
                                      "an executor clips its actions to them"),
                                     (("s", "s_next"), "state", STATE_MARGIN,
                                      "the task's states lie in that box")):
        lo = np.asarray(config[f"{side}_lower"], dtype=float)
        hi = np.asarray(config[f"{side}_upper"], dtype=float)
        tol = margin * (hi - lo)
        for name in names:
            if name not in transitions or transitions[name] is None:
                continue
            x = np.asarray(transitions[name], dtype=float)
            if x.size == 0:
                continue
            x = x.reshape(x.shape[0], -1)
            bad = np.any((x < lo - tol) | (x > hi + tol), axis=1)
            if bad.any():
                i = int(np.argmax(bad))
                bounds = f"the {side} bounds {lo.tolist()}..{hi.tolist()}"
                if side == "state":
                    bounds = f"{margin:g} box width(s) of the feature grid's box {lo.tolist()}..{hi.tolist()}"
                raise ValueError(f"{what}: {name} row {i} = {x[i].tolist()} is outside {bounds} ({why}; "
                                 f"{int(bad.sum())} such row(s))")


REPS_SAMPLES = ("current", "all")


class LearnerSession:
    def __init__(self, learner_cfg: dict, samples_per_iteration: int, run_id: str = "run",
                 reps_samples: str = "current", run_base: str | None = None):
        if int(samples_per_iteration) < 1:
            raise ValueError(f"samples_per_iteration: must be >= 1, got {samples_per_iteration!r}")
        if reps_samples not in REPS_SAMPLES:
            raise ValueError(f"reps_samples: must be one of {', '.join(REPS_SAMPLES)}, got {reps_samples!r}")
        self.pi = PolicyIteration(learner_config(learner_cfg))
        self.samples_per_iteration = int(samples_per_iteration)
        self.run_id = str(run_id)
        # the configured run id this one was made from (unique_run_id): policies of any session
        # made from it are this learner's lineage (not of unknown provenance)
        self.run_base = str(run_id if run_base is None else run_base)
        self.reps_samples = reps_samples
        self.consumed: list[str] = []  # episode keys, in order
        self._consumed_set: set[str] = set()
        self.digests: dict[str, str] = {}  # key -> content digest, where the caller gave one
        self.skipped = 0
        self.stale_samples = 0  # samples of an older policy: LSTD only
        self.around_iterate = contextlib.nullcontext  # e.g. more BLAS threads for the solves
        self._name_policy(self.pi.policy)

    # -- state ---------------------------------------------------------------------------------
    @property
    def policy(self):
        return self.pi.policy

    @property
    def iteration(self):
        return self.pi.iteration

    @property
    def converged(self):
        return self.pi.converged

    @property
    def n_pending(self):
        return self.pi.n_pending

    def _name_policy(self, policy):
        policy.policy_id = f"{self.run_id}/it{policy.iteration}"

    # -- episodes ------------------------------------------------------------------------------
    def is_used(self, key: str) -> bool:
        return str(key) in self._consumed_set

    def add_episode(self, key: str, transitions: dict, policy_ids=None, digest: str | None = None) -> list:
        """Add one finished episode's transitions (dict of arrays, see TRANSITION_KEYS);
        ``policy_ids`` (N,) names the policy that chose each transition's action (None: all
        current). ``digest`` (optional) identifies the content: a used key arriving again with
        another digest raises EpisodeConflict.

        Returns a list of (report, policy) for the iterations this triggered (zero or one).
        An episode whose key was used before is skipped (returns []).
        """
        key = str(key)
        if key in self._consumed_set:
            old = self.digests.get(key)
            if digest is not None and old is not None and old != digest:
                raise EpisodeConflict(f"episode {key} arrived again with other content (two hands under one "
                                      "name, or a bag rewritten?): not used again")
            self.skipped += 1
            return []
        missing = [k for k in TRANSITION_KEYS if k not in transitions]
        if missing:
            raise ValueError(f"transitions of {key}: missing {', '.join(missing)}")
        n = int(np.asarray(transitions["r"]).size)
        for k in TRANSITION_KEYS:  # all or nothing: no half-added episode when a part is bad
            x = np.asarray(transitions[k])
            if x.shape[:1] != (n,):
                raise ValueError(f"transitions of {key}: {k} has {x.shape[0] if x.ndim else 0} rows, r has {n}")
            if k != "terminal" and not np.all(np.isfinite(x.astype(float))):
                raise ValueError(f"transitions of {key}: {k} has non-finite values")
        check_ranges(self.pi.config, transitions, f"transitions of {key}")
        current = self._current_mask(policy_ids, n) if n else np.zeros(0, dtype=bool)
        iterates = not self.converged and self.pi.n_pending + int(current.sum()) >= self.samples_per_iteration
        # an iteration that fails must not keep this episode's samples (every later iteration
        # would fail on them): the state before the episode is kept until the iteration succeeded
        before = (copy.deepcopy(self.pi), self.stale_samples) if iterates else None
        if n:
            cols = [np.asarray(transitions[k]) for k in TRANSITION_KEYS]
            if current.all():
                self.pi.add_samples(*cols)
            else:
                # the same split offline and live: current rows first (LSTD + AC-REPS), then the rest
                if current.any():
                    self.pi.add_samples(*(c[current] for c in cols))
                self.pi.add_samples(*(c[~current] for c in cols), improve=False)
                self.stale_samples += int((~current).sum())
        if iterates:
            try:
                with self.around_iterate():
                    report, policy = self.pi.iterate()
            except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
                self.pi, self.stale_samples = before
                raise IterationFailed(f"episode {key}: the policy-iteration step it completed failed "
                                      f"({type(exc).__name__}: {exc}); the episode is not used and the learner "
                                      f"is as before it (iteration {self.iteration}, "
                                      f"{self.n_pending} samples pending)") from None
        self.consumed.append(key)
        self._consumed_set.add(key)
        if digest is not None:
            self.digests[key] = str(digest)
        if not iterates:
            return []
        self._name_policy(policy)
        report["policy_id"] = policy.policy_id
        report["episodes"] = len(self.consumed)
        return [(report, policy)]

    def _current_mask(self, policy_ids, n):
        if policy_ids is None or self.reps_samples == "all":
            return np.ones(n, dtype=bool)
        pids = np.asarray(policy_ids, dtype=object).ravel()
        if pids.size != n:
            raise ValueError(f"policy_ids: {pids.size} ids for {n} transitions")
        cur, own = self.pi.policy.policy_id, self._lineage()
        return np.array([p == cur or not own.match(str(p)) for p in pids], dtype=bool)

    def _lineage(self):
        """Policy ids of this learner's sessions: ``<run_id>/it<k>``, and ``<run_base>-<suffix>/it<k>``
        of any session made from the same configured run id (an earlier learner started afresh;
        a learner before unique run ids named its policies ``<run_base>/it<k>``: unknown here)."""
        alts = [re.escape(self.run_id), re.escape(self.run_base) + "-[0-9a-z]+"]
        return re.compile(f"^(?:{'|'.join(alts)})/it")

    # -- checkpoints ---------------------------------------------------------------------------
    def state_dict(self) -> dict:
        d = self.pi.state_dict()
        d["format"] = _FORMAT
        d["session_json"] = json.dumps({"samples_per_iteration": self.samples_per_iteration,
                                        "run_id": self.run_id, "run_base": self.run_base,
                                        "consumed": self.consumed,
                                        "reps_samples": self.reps_samples, "digests": self.digests,
                                        "stale_samples": self.stale_samples})
        return d

    def save(self, path) -> Path:
        """Write the checkpoint atomically to ``path`` (an .npz file)."""
        buf = io.BytesIO()
        np.savez(buf, **{k: np.asarray(v) for k, v in self.state_dict().items()})
        return write_atomic(path, buf.getvalue())

    @classmethod
    def load(cls, path) -> "LearnerSession":
        """Resume from a checkpoint written by :meth:`save`. Raises CheckpointError naming the
        file and what is wrong with it."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise
        except Exception as exc:
            raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
        fmt = str(d["format"].item()) if "format" in d else ""
        if fmt != _FORMAT:
            raise CheckpointError(f"{path}: not a dexrl_ros learner checkpoint (format {fmt!r})")
        try:
            meta = json.loads(str(d["session_json"].item()))
            self = cls.__new__(cls)
            self.pi = PolicyIteration.from_state_dict(d)
            self.samples_per_iteration = int(meta["samples_per_iteration"])
            self.run_id = str(meta["run_id"])
            self.run_base = str(meta.get("run_base", self.run_id))  # checkpoints before unique run ids
            self.consumed = list(meta["consumed"])
            self._consumed_set = set(self.consumed)
            self.reps_samples = str(meta.get("reps_samples", "all"))  # checkpoints before the fleet: all
            if self.reps_samples not in REPS_SAMPLES:
                raise CheckpointError(f"{path}: reps_samples {self.reps_samples!r} is not one of {REPS_SAMPLES}")
            self.digests = {str(k): str(v) for k, v in dict(meta.get("digests", {})).items()}
            self.stale_samples = int(meta.get("stale_samples", 0))
            self.around_iterate = contextlib.nullcontext
            self.skipped = 0
            self._name_policy(self.pi.policy)
            b = self.pi._batch
            try:  # a checkpoint of a learner that took out-of-range rows would fail every iteration
                check_ranges(self.pi.config, {k: b[k] for k in ("s", "a", "s_next", "a_next")},
                             "its pending AC-REPS batch")
            except ValueError as exc:
                raise CheckpointError(f"{path}: {exc}: written before episodes were checked; every "
                                      "iteration would fail on it") from None
        except CheckpointError:
            raise
        except Exception as exc:
            raise CheckpointError(f"{path}: damaged checkpoint ({type(exc).__name__}: {exc})") from None
        return self


def unique_run_id(base: str, now: float | None = None, token: bytes | None = None) -> str:
    """``<base>-<time><random>``: the run id of a fresh learner session (e.g. ``run-tmb8k2q3f1c``:
    seconds since the epoch in base 36, then 4 random hex digits). A learner started afresh under
    the same configured ``run_id`` (resume:=false, checkpoint deleted) then names its policies
    differently from the previous one's, whose episodes may still be in the collectors' histories:
    they are not taken as drawn from the current policy. A resumed session keeps the run id of
    its checkpoint."""
    import os
    import time

    t = int(time.time() if now is None else now)
    digits = "0123456789abcdefghijklmnopqrstuvwxyz"
    stamp = ""
    while True:
        t, d = divmod(t, 36)
        stamp = digits[d] + stamp
        if not t:
            break
    return f"{base}-{stamp}{(os.urandom(2) if token is None else token).hex()}"


def ignored_on_resume(session: "LearnerSession", learner_cfg: dict, samples_per_iteration: int, run_id: str,
                      reps_samples: str) -> list:
    """What a resumed ``session`` keeps from its checkpoint although it was configured otherwise
    (its node's parameters / learning.yaml): one ``name given (checkpoint: value)`` per
    difference. A checkpoint run id ``<run_id>-<suffix>`` (:func:`unique_run_id`) is no difference."""
    out = []
    if int(samples_per_iteration) != session.samples_per_iteration:
        out.append(f"samples_per_iteration {int(samples_per_iteration)} (checkpoint: {session.samples_per_iteration})")
    if reps_samples != session.reps_samples:
        out.append(f"reps_samples {reps_samples!r} (checkpoint: {session.reps_samples!r})")
    if run_id != session.run_id and not session.run_id.startswith(f"{run_id}-"):
        out.append(f"run_id {run_id!r} (checkpoint: {session.run_id!r})")
    mine, ck = json.loads(json.dumps(learner_config(learner_cfg))), session.pi.config
    for k in sorted(set(mine) | set(ck)):
        if mine.get(k) != ck.get(k):
            out.append(f"{k} {mine.get(k)!r} (checkpoint: {ck.get(k)!r})")
    return out


def read_order(path) -> tuple[list, str]:
    """(episode keys in the order the learner used them, run_id) from a learner checkpoint:
    what ``dexrl learn --order`` replays."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            fmt = str(z["format"].item()) if "format" in z.files else ""
            meta = json.loads(str(z["session_json"].item())) if "session_json" in z.files else None
    except FileNotFoundError:
        raise
    except Exception as exc:
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if fmt != _FORMAT or meta is None:
        raise CheckpointError(f"{path}: not a dexrl_ros learner checkpoint (format {fmt!r})")
    return [str(k) for k in meta["consumed"]], str(meta["run_id"])


def bag_fleet_key(bag_path) -> str | None:
    """The fleet key a collector wrote into an episode bag (metadata.yaml custom_data
    ``dexrl.fleet_key``), or None."""
    import yaml

    meta = Path(bag_path) / "metadata.yaml"
    if not meta.is_file():
        return None
    try:
        info = yaml.load(meta.read_text(), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
        key = (info["rosbag2_bagfile_information"].get("custom_data") or {}).get("dexrl.fleet_key")
    except Exception:
        return None
    return str(key) if key else None


def episode_key(bag_path) -> str:
    """The identity of an episode bag: the fleet key the collector wrote into it, else its
    resolved absolute path."""
    return bag_fleet_key(bag_path) or str(Path(bag_path).resolve())


def bag_episodes(path, report=None, task_state_topic="task_state", raw_topics=None, key=None):
    """(key, transitions dict, Transitions) for every episode under ``path`` (a bag, a run
    folder, ...), in bag order -- what a collector publishes per finished bag (EpisodeSamples),
    and offline learning per found bag. A collector bag holds one episode, keyed by its fleet key
    (:func:`episode_key`); a bag holding several (``ros2 bag record``) is split, each keyed
    ``<key>#episode=<id>``. ``Transitions.policy_ids`` names each transition's policy.
    ``key``: the key of the one bag ``path`` is, when the caller knows it (the collector that
    just wrote it), instead of reading it from the bag's metadata."""
    from dexrl_ros.bags.reader import find_bags
    from dexrl_ros.bags.transitions import transitions_from_bag

    bags = find_bags(path, report)
    for bag in bags:
        t = transitions_from_bag(bag, task_state_topic, report=report, raw_topics=raw_topics)
        yield from split_episodes(key if key and len(bags) == 1 else episode_key(bag), t)


def split_episodes(key, t):
    """(key, transitions dict, Transitions) per episode of one bag's Transitions ``t``."""
    parts = t.by_episode()
    if len(parts) <= 1:
        yield key, dict(zip(TRANSITION_KEYS, t.arrays())), t
        return
    for eid, part in parts:
        yield f"{key}#episode={eid}", dict(zip(TRANSITION_KEYS, part.arrays())), part


def recorded_episodes(bag_path, key, task_states):
    """What :func:`bag_episodes` reads back from a collector's just-finished episode bag, from the
    task states the collector decoded while recording it (in the bag's read order): no second
    read of the bag. Same function, same result (test/fleet/test_fleet_pure.py)."""
    from dexrl_ros.bags.transitions import transitions_from_task_states

    return list(split_episodes(key, transitions_from_task_states(task_states, str(Path(bag_path)),
                                                                   complete_only=False)))


def full_learner_config(cfg: dict) -> dict:
    """A learner config with every setting filled in, as a checkpoint holds it."""
    from dexrl_ros.learning.config import learner_config

    return learner_config(cfg)


def learner_settings(learning_yaml=None, section="stabilisation"):
    """(learner config dict, samples_per_iteration, steps_per_episode) of a config/learning.yaml
    section."""
    from dexrl_ros.learning.config import load_config

    cfg = load_config(learning_yaml)
    if section not in cfg:
        raise ValueError(f"{learning_yaml or 'config/learning.yaml'}: no section '{section}'")
    sec = cfg[section]
    return sec["learner"], sec["samples_per_iteration"], sec["steps_per_episode"]
