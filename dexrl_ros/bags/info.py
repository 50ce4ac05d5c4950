"""``dexrl bag info``: what is in a bag, a run folder or a .mcap -- episodes, samples, topics and
message counts, e-stops and their reasons, return per episode, the hand's dynamics per episode
(hand/dynamics, dexrl_msgs/HandDynamics: drawn per episode under domain randomisation) -- plus
warnings and dropped data."""

from __future__ import annotations

from ..sim import dynamics as sim_dynamics
from .reader import Report, open_bags
from .recorder import REASON_TEXT
from .transitions import match_topic, transitions_from_task_states

SAFETY_REASONS = {0: "none", 1: "over_pressure", 2: "workspace", 3: "non_finite", 4: "out_of_range",
                  5: "stale", 6: "command_bounds", 7: "manual", 8: "monitor_lost"}


def _episode_dynamics(records, episode_id):
    """The HandDynamics record {name: value} in force for an episode (its own message when the bag
    has one, else the latest), with 'randomised' and 'backend'; None when there is none."""
    if not records:
        return None
    own = [m for m in records if int(m.episode_id) == int(episode_id)]
    chosen = (own or records)[-1]
    return {"values": sim_dynamics.from_message(chosen), "randomised": bool(chosen.randomised),
            "backend": str(chosen.backend), "episode_id": int(chosen.episode_id)}


def bag_info(path, task_state_topic="task_state", safety_topic="safety/status", report=None,
             dynamics_topic=sim_dynamics.TOPIC):
    """A dict describing everything under ``path`` (see :func:`format_info`)."""
    report = report if report is not None else Report()
    bags = open_bags(path, report)
    out = {"path": str(path), "bags": [], "episodes": [], "estops": [], "samples": 0}
    seen_stops = set()  # (tripped_at, reason, signal): a latched stop repeated in later bags is one e-stop
    for bag in bags:
        with bag:
            b = {"path": str(bag.path), "storage": bag.storage, "salvaged": bag.salvaged,
                 "topics": {t: (i.msgtype, i.count) for t, i in sorted(bag.topics.items())}}
            b["messages"] = sum(c for _, c in b["topics"].values())
            out["bags"].append(b)
            ts_topic = match_topic(bag.topics, task_state_topic)
            sf_topic = match_topic(bag.topics, safety_topic)
            dyn_topic = match_topic(bag.topics, dynamics_topic)
            if ts_topic is None:
                report.warn(bag.path, f"no {task_state_topic} topic: episodes and returns unknown")
            wanted = [t for t in (ts_topic, sf_topic, dyn_topic) if t]
            task_states, dyn_msgs, was_stopped = [], [], False
            first_t = None
            for rec in bag.records(wanted):
                first_t = rec.t_ns if first_t is None else first_t
                if rec.topic == ts_topic:
                    task_states.append(rec.msg)
                elif rec.topic == dyn_topic:
                    dyn_msgs.append(rec.msg)
                elif rec.topic == sf_topic:
                    m = rec.msg
                    key = (int(m.tripped_at.sec), int(m.tripped_at.nanosec), int(m.reason), str(m.signal))
                    if m.stopped and not was_stopped and key not in seen_stops:
                        seen_stops.add(key)
                        out["estops"].append({
                            "bag": str(bag.path), "t_ns": rec.t_ns,
                            "reason": SAFETY_REASONS.get(int(m.reason), str(int(m.reason))),
                            "reason_text": str(m.reason_text), "signal": str(m.signal),
                            "value": float(m.value), "threshold": float(m.threshold)})
                    was_stopped = bool(m.stopped)
            t = transitions_from_task_states(task_states, str(bag.path), complete_only=bag.salvaged)
            for w in t.warnings:
                if w not in report.warnings:
                    report.warnings.append(w)
            report.dropped.update(t.dropped)
            out["samples"] += len(t)
            single = len(t.episodes) == 1 and "dexrl.reason_text" in bag.custom_data
            for e in t.episodes:
                if single and e.end == "none":  # the collector's reason (e.g. aborted)
                    e.reason_text = bag.custom_data["dexrl.reason_text"]
                try:
                    dyn = _episode_dynamics(dyn_msgs, e.episode_id)
                except ValueError as exc:
                    report.warn(bag.path, f"{dynamics_topic}: {exc}")
                    dyn = None
                out["episodes"].append({
                    "bag": str(bag.path), "episode_id": e.episode_id, "task_states": e.task_states,
                    "samples": e.transitions, "return": e.episode_return, "end": e.end,
                    "reason": REASON_TEXT.get(e.reason, str(e.reason)) if e.end != "none" else "-",
                    "reason_text": e.reason_text, "policy_ids": list(e.policy_ids), "dynamics": dyn})
    out["warnings"] = list(report.warnings)
    out["dropped"] = dict(report.dropped)
    out["skipped"] = [str(p) for p in report.skipped]
    return out


def format_info(info) -> str:
    lines = [f"path: {info['path']}"]
    nb = len(info["bags"])
    total = sum(b["messages"] for b in info["bags"])
    lines.append(f"bags: {nb}   episodes: {len(info['episodes'])}   samples (transitions): {info['samples']}"
                 f"   messages: {total}")
    topics = {}
    for b in info["bags"]:
        for t, (typ, c) in b["topics"].items():
            prev = topics.get(t, (typ, 0))
            topics[t] = (typ, prev[1] + c)
    storages = sorted({b["storage"] + (" (salvaged)" if b["salvaged"] else "") for b in info["bags"]})
    lines.append(f"storage: {', '.join(storages) or '-'}")
    lines.append("topics:")
    w = max((len(t) for t in topics), default=5)
    for t, (typ, c) in sorted(topics.items()):
        lines.append(f"  {t:<{w}}  {c:>8}  {typ}")
    if info["episodes"]:
        lines.append("episodes:")
        lines.append(f"  {'id':>6} {'steps':>6} {'samples':>7} {'return':>12}  end        reason            policy")
        for e in info["episodes"]:
            end_reason = e["reason_text"] or e["reason"]
            lines.append(f"  {e['episode_id']:>6} {e['task_states']:>6} {e['samples']:>7} {e['return']:>12.4f}"
                         f"  {e['end']:<10} {end_reason:<17} {','.join(e['policy_ids'])}")
    with_dyn = [e for e in info["episodes"] if e.get("dynamics")]
    if with_dyn:
        lines.append("hand dynamics per episode (hand/dynamics):")
        for e in with_dyn:
            d = e["dynamics"]
            how = "randomised" if d["randomised"] else "config"
            lines.append(f"  {e['episode_id']:>6} {how}: " + ", ".join(sim_dynamics.describe(d["values"])))
    ends = {}
    for e in info["episodes"]:
        if e["end"] == "terminal":
            ends[e["reason"]] = ends.get(e["reason"], 0) + 1
    lines.append(f"terminal episodes by reason: {', '.join(f'{k} {v}' for k, v in sorted(ends.items())) or 'none'}")
    if info["estops"]:
        lines.append(f"e-stops (safety monitor): {len(info['estops'])}")
        for s in info["estops"]:
            lines.append(f"  {s['reason']}: {s['signal']} = {s['value']:g} (limit {s['threshold']:g})"
                         f"  [{s['bag']}]")
    else:
        lines.append("e-stops (safety monitor): none")
    if info["dropped"]:
        lines.append("dropped: " + ", ".join(f"{k} {v}" for k, v in sorted(info["dropped"].items())))
    if info["warnings"]:
        lines.append(f"warnings ({len(info['warnings'])}):")
        lines.extend(f"  {w}" for w in info["warnings"])
    return "\n".join(lines)
