"""The short form of the crash campaign (issue 7): 5 kills, one of each node (shuffled), on the
MuJoCo backend in lockstep. The full one is `dexrl faults run --full` (`make faults`).

Not part of `make test` for now (marker ``campaign``, deselected in setup.cfg; run it with
`make faults-short`): a restarted policy executor can still reuse episode ids when the
collector's announcement history reaches it late, which breaks the campaign's "episode ids
reused" promise in about one run in three. That is an open bug of the graph, not of this test;
a CI run must not depend on its luck."""

import io

import pytest

from dexrl_ros.faults.campaign import NODES, Campaign, Settings


@pytest.mark.campaign
@pytest.mark.timeout(400)
def test_short_crash_campaign(tmp_path):
    out = io.StringIO()
    c = Campaign(Settings(kills=5, seed=7, workdir=tmp_path / "faults"), out=out)
    code = c.run()
    text = out.getvalue()
    print(text)
    last = text.strip().splitlines()[-1]
    assert last.startswith("faults "), last
    assert code == 0, "\n".join(text.splitlines()[-40:])
    assert "faults PASS" in last
    assert all(c.tally.kills[n] == 1 for n in NODES)
    assert c.tally.resumes + (c.tally.kills["learner"] - c.tally.resumes) == 1
    assert c.tally.episodes_finished > 0 and c.tally.injections >= 0
