"""The short form of the crash campaign (issue 7): 5 kills, one of each node (shuffled), on the
MuJoCo backend in lockstep, in `make test` and so in CI (alone: `make faults-short`). The full
one is `dexrl faults run --full` (`make faults`). Every promise of the campaign must hold; a
broken one fails the test with the campaign's table and the reasons."""

import io

import pytest

from dexrl_ros.faults.campaign import NODES, Campaign, Settings
from dexrl_ros.faults.promises import EpisodeIds, Episodes, MonitorRestart, MonitorTimeout, OverPressure, PolicyKept


@pytest.mark.campaign
@pytest.mark.timeout(400)
def test_short_crash_campaign(tmp_path):
    out = io.StringIO()
    c = Campaign(Settings(kills=5, seed=7, workdir=tmp_path / "faults"), out=out)
    code = c.run()
    text = out.getvalue()
    (tmp_path / "faults" / "report.txt").write_text(text)  # next to the node logs, for a failed CI run
    print(text)
    last = text.strip().splitlines()[-1]
    assert last.startswith("faults "), last
    assert code == 0, "\n".join(text.splitlines()[-40:])
    assert "faults PASS" in last
    assert all(c.tally.kills[n] == 1 for n in NODES)
    # the checks ran on something: the first cycle always injects an over-pressure pulse, and each
    # kind of kill was checked once
    assert c.ev.injections >= 1 and c.promise(OverPressure).frames >= 1
    assert c.promise(MonitorRestart).checked == 1 and len(c.promise(MonitorTimeout).stop_ms) == 1
    assert c.promise(PolicyKept).kept == 1
    assert c.promise(Episodes).finished > 0 and c.promise(EpisodeIds).reused == 0
