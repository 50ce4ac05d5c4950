"""dexrl_ros.integrity.PublisherCheck without ROS: who may publish on a topic, with exact names
and with patterns (the learner's collectors: any hand's ``sample_collector``)."""

from hypothesis import given
from hypothesis import strategies as st

from dexrl_ros.integrity import UNKNOWN_NODE, Endpoint, PublisherCheck, resolve

COLLECTORS = resolve(["/*/sample_collector", "/sample_collector"], "/fleet")


def _check(expected, **kw):
    return PublisherCheck("/fleet/episode_samples", expected, **kw)


def test_relative_names_and_patterns_resolve_in_the_checking_nodes_namespace():
    assert resolve(["learner", "/learner", "*/collector", "  "], "/fleet") == \
        frozenset({"/fleet/learner", "/learner", "/fleet/*/collector"})


@given(st.lists(st.from_regex(r"[a-z][a-z0-9_]{0,10}", fullmatch=True), min_size=1, max_size=6, unique=True))
def test_every_hands_collector_is_expected_and_no_other_node(hands):
    c = _check(COLLECTORS)
    eps = [Endpoint(f"/{h}/sample_collector", (i,)) for i, h in enumerate(hands)]
    eps.append(Endpoint("/sample_collector", (99,)))
    assert c.update(eps, 0.0) == (True, "")
    for intruder in ("/intruder", f"/{hands[0]}/sample_collector_2", f"/{hands[0]}/learner", "/sample_collectorx"):
        ok, text = c.update(eps + [Endpoint(intruder, (1000,))], 1.0)
        assert not ok and intruder in text and "/*/sample_collector" in text


def test_a_pattern_checks_each_matched_node_for_duplicates():
    c = _check(COLLECTORS, duplicate_grace=30.0)
    a, b = Endpoint("/hand1/sample_collector", (1,)), Endpoint("/hand2/sample_collector", (2,))
    a2 = Endpoint("/hand1/sample_collector", (3,))  # hand 1's collector restarted: its old endpoint lingers
    assert c.update([a, b, a2], 0.0)[0]
    assert "/hand1/sample_collector x2" in c.note() and "hand2" not in c.note()
    ok, text = c.update([a, b, a2], 31.0)
    assert not ok and "/hand1/sample_collector (twice for 30 s)" in text
    assert c.update([a2, b], 32.0) == (True, "")  # the old one left (lease over)


def test_a_nameless_publisher_is_never_taken_for_a_pattern_match():
    c = _check(frozenset({"*"}), unknown_grace=3.0)
    nameless = Endpoint(UNKNOWN_NODE, (7,))
    assert c.update([nameless], 0.0)[0]  # within the grace
    ok, text = c.update([nameless], 3.5)
    assert not ok and "unnamed" in text
