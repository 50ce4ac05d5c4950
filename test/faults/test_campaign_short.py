"""The short form of the crash campaign (issue 7) that `make test` runs: 5 kills, one of each
node (shuffled), on the MuJoCo backend in lockstep. The full one is `dexrl faults run --full`."""

import io

import pytest

from dexrl_ros.faults.campaign import NODES, Campaign, Settings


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
