"""The experiments' protocols: trial counts as in ../shared/BENCHMARKS.md, valid scenarios, poses
the robot fits in. (Running them is `tnr experiment NAME`, a benchmark, not a test.)"""
import math

import pytest

from nav.errors import ConfigError
from sim import experiments
from sim.scenario import scenario_from_dict, scenario_to_dict

COUNTS = {"ssm-table1": 6, "ssm-fig4": 8, "ssm-lateral": 8, "ssm-start": 11, "ssm-kidnap": 12, "ssm-outdoor": 1,
          "robustness": 4 * 6 * 2 * 3}  # families x severities x navigators x seeds (issue 9: >= 6, both, >= 3)


@pytest.mark.parametrize("name", sorted(COUNTS))
def test_protocol_has_the_papers_cases_and_valid_scenarios(name):
    cases = experiments.EXPERIMENTS[name].cases()
    assert len(cases) == COUNTS[name]
    for c in cases:
        assert scenario_from_dict(scenario_to_dict(c.config)) == c.config  # each case is a loadable scenario


def test_table1_uses_5_candidates_in_bright_and_10_in_the_dark():
    cases = experiments.EXPERIMENTS["ssm-table1"].cases()
    ssm = {c.keys["lighting"]: c.config.nav.vpr.N for c in cases if c.keys["system"] == "ssm-nav"}
    assert ssm == {"bright": 5, "dark": 10, "very-dark": 10}


def test_kidnap_poses_face_out_and_leave_room_to_turn():
    import scenes
    from sim.perturb import robot_collides
    from sim.world import World

    poses = experiments._kidnap_poses()
    assert [n.split()[0] for n, _ in poses] == ["pillar"] * 4 + ["room"] * 4 + ["random"] * 4
    for name, p in poses[:8]:
        outward = math.atan2(p.y, p.x)  # away from the pillar / towards the room's corner
        assert abs((p.yaw - outward + math.pi) % (2 * math.pi) - math.pi) < math.radians(20), name
    world = World(scenes.build("lab"), camera=experiments.TrialConfig().camera)
    for name, p in poses:  # free at every heading, in 5 deg steps (the protocol checks 10 deg steps)
        assert not any(robot_collides(world, experiments.Pose2D(p.x, p.y, math.radians(a)))
                       for a in range(0, 360, 5)), name
    world.close()


def test_overrides_change_every_case_and_bad_ones_are_named():
    o = experiments.parse_overrides(['nav.search="creep-turn"', "nav.lost_score=0.0", "repeat.laps=1"])
    assert o == {"nav.search": "creep-turn", "nav.lost_score": 0.0, "repeat.laps": 1}
    c = experiments._overridden(experiments.TrialConfig(), o)
    assert (c.nav.search, c.nav.lost_score, c.repeat.laps) == ("creep-turn", 0.0, 1)
    with pytest.raises(ConfigError, match="not TOML.*quote strings"):
        experiments.parse_overrides(["nav.search=creep-turn"])
    with pytest.raises(ConfigError, match="nav.serch: unknown key"):
        experiments._overridden(experiments.TrialConfig(), {"nav.serch": "scan"})
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        experiments.parse_overrides(["nav.search"])


def test_unknown_experiment_names_the_choices(tmp_path):
    with pytest.raises(ConfigError, match="ssm-table1"):
        experiments.run_experiment("ssm-table9", tmp_path)


def test_robustness_rows_pool_the_seeds_and_name_where_each_navigator_breaks():
    cases = [c for c in experiments.EXPERIMENTS["robustness"].cases() if c.keys["family"] == "camera"]

    def record(c):  # a synthetic outcome: SSM-Nav fails from severity 0.6 on, Bear-Nav one seed in three at 0.8+
        fails = (c.keys["navigator"] == "ssm-nav" and c.keys["severity"] >= 0.6) or (
            c.keys["navigator"] == "bearnav" and c.keys["severity"] >= 0.8 and c.keys["seed"] == 0)
        return {"status": "ok", "metrics": {"success": not fails, "completion": 0.5 if fails else 1.0,
                                            "max_lateral_error_m_avg": 1.0 if fails else 0.05}}

    rows, breaks = experiments._robustness_rows(cases, [record(c) for c in cases], [None] * len(cases))
    by = {(r["navigator"], r["severity"]): r for r in rows}
    assert len(rows) == 12 and all(r["trials"] == 3 for r in rows)
    assert by[("ssm-nav", 0.4)]["success_rate"] == 1.0 and by[("ssm-nav", 0.6)]["success_rate"] == 0.0
    assert by[("bearnav", 0.8)]["success_rate"] == pytest.approx(2 / 3)
    assert by[("ssm-nav", 0.6)]["max_lateral_error_m"] == 1.0
    assert breaks["camera / ssm-nav: success below 0.5 from severity"] == 0.6
    assert breaks["camera / bearnav: success below 0.5 from severity"] == "never"
