"""The learner's bookkeeping around :class:`dexrl_ros.learning.iteration.PolicyIteration`, as
plain Python (no ROS): shared by the learner node (live) and ``dexrl learn`` (offline), so that
the same episodes in the same order give the same policy.

Batching rule: episodes are added whole, in the order they finished; as soon as at least
``samples_per_iteration`` new transitions are in, one policy-iteration step runs (LSTD on all data
through the incremental sums, AC-REPS on the new batch). Each episode is identified by a key (its
bag path, or its episode id) and is used at most once, also across restarts.

Checkpoints are written atomically after every iteration (a temporary file in the same folder,
flushed to disk, then renamed over the old one): a crash leaves the previous checkpoint or the
new one, never half a file. They hold the PolicyIteration state (A_hat, b_hat, policy, counters,
random state) plus the keys of the episodes used and the samples not yet iterated on.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from dexrl_ros.fileio import write_atomic
from dexrl_ros.learning.config import learner_config
from dexrl_ros.learning.iteration import PolicyIteration

TRANSITION_KEYS = ("s", "a", "r", "s_next", "a_next", "terminal")
_FORMAT = "dexrl_ros.learner_checkpoint/1"


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used (unreadable, truncated, of another format)."""


class LearnerSession:
    def __init__(self, learner_cfg: dict, samples_per_iteration: int, run_id: str = "run"):
        if int(samples_per_iteration) < 1:
            raise ValueError(f"samples_per_iteration: must be >= 1, got {samples_per_iteration!r}")
        self.pi = PolicyIteration(learner_config(learner_cfg))
        self.samples_per_iteration = int(samples_per_iteration)
        self.run_id = str(run_id)
        self.consumed: list[str] = []  # episode keys, in order
        self._consumed_set: set[str] = set()
        self.skipped = 0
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
    def add_episode(self, key: str, transitions: dict) -> list:
        """Add one finished episode's transitions (dict of arrays, see TRANSITION_KEYS).

        Returns a list of (report, policy) for the iterations this triggered (zero or one).
        An episode whose key was used before is skipped (returns []).
        """
        key = str(key)
        if key in self._consumed_set:
            self.skipped += 1
            return []
        missing = [k for k in TRANSITION_KEYS if k not in transitions]
        if missing:
            raise ValueError(f"transitions of {key}: missing {', '.join(missing)}")
        n = int(np.asarray(transitions["r"]).size)
        if n:
            self.pi.add_samples(*(transitions[k] for k in TRANSITION_KEYS))
        self.consumed.append(key)
        self._consumed_set.add(key)
        if self.converged or self.pi.n_pending < self.samples_per_iteration:
            return []
        report, policy = self.pi.iterate()
        self._name_policy(policy)
        report["policy_id"] = policy.policy_id
        report["episodes"] = len(self.consumed)
        return [(report, policy)]

    # -- checkpoints ---------------------------------------------------------------------------
    def state_dict(self) -> dict:
        d = self.pi.state_dict()
        d["format"] = _FORMAT
        d["session_json"] = json.dumps({"samples_per_iteration": self.samples_per_iteration,
                                        "run_id": self.run_id, "consumed": self.consumed})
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
            self.consumed = list(meta["consumed"])
            self._consumed_set = set(self.consumed)
            self.skipped = 0
            self._name_policy(self.pi.policy)
        except CheckpointError:
            raise
        except Exception as exc:
            raise CheckpointError(f"{path}: damaged checkpoint ({type(exc).__name__}: {exc})") from None
        return self


def episode_key(bag_path) -> str:
    """The identity of an episode bag: its resolved absolute path."""
    return str(Path(bag_path).resolve())


def bag_episodes(path, report=None, task_state_topic="task_state", raw_topics=None):
    """(key, transitions dict, Transitions) for every episode under ``path`` (a bag, a run
    folder, ...), in bag order -- what the live learner feeds per announced bag, and offline
    learning per found bag. A collector bag holds one episode, keyed by its path; a bag holding
    several (``ros2 bag record``) is split, each keyed ``<path>#episode=<id>``."""
    from dexrl_ros.bags.reader import find_bags
    from dexrl_ros.bags.transitions import transitions_from_bag

    for bag in find_bags(path, report):
        t = transitions_from_bag(bag, task_state_topic, report=report, raw_topics=raw_topics)
        parts = t.by_episode()
        if len(parts) <= 1:
            yield episode_key(bag), dict(zip(TRANSITION_KEYS, t.arrays())), t
            continue
        for eid, part in parts:
            yield f"{episode_key(bag)}#episode={eid}", dict(zip(TRANSITION_KEYS, part.arrays())), part


def learner_settings(learning_yaml=None, section="stabilisation"):
    """(learner config dict, samples_per_iteration, steps_per_episode) of a config/learning.yaml
    section."""
    from dexrl_ros.learning.config import load_config

    cfg = load_config(learning_yaml)
    if section not in cfg:
        raise ValueError(f"{learning_yaml or 'config/learning.yaml'}: no section '{section}'")
    sec = cfg[section]
    return sec["learner"], sec["samples_per_iteration"], sec["steps_per_episode"]
