"""The navigation study's paired comparisons (navigation.md): each two variants on the same
sampled robots, the infeasible ones left out, with the exact McNemar test; and two studies
of the same robots (navigate-compare) paired the same way."""
from __future__ import annotations

import json

import pytest

from tensegrity_eval.planning.study import (StudyMismatchError, between_markdown,
                                                 between_studies, join_studies,
                                                 paired_comparisons, paired_markdown,
                                                 write_study)


def runs(reached: dict[tuple[str, bool], list[bool]], infeasible=(), goal="downhill"):
    rows = []
    for (objective, replan), hits in reached.items():
        for j, hit in enumerate(hits):
            bad = j in infeasible
            rows.append({"goal": goal, "objective": objective, "replan": replan, "sample": j,
                         "outcome": "infeasible" if bad else "reached" if hit else "failed",
                         "reached": hit and not bad, "gaits": 3, "sim_s": 30.0,
                         "distance_m": 0.05, "reason": "", "predicted_p": 0.5})
    return rows


def test_replanning_and_open_loop_are_compared_on_the_samples_both_counted():
    rows = runs({("robust", True): [True] * 8 + [False] * 2,
                 ("robust", False): [False] * 6 + [True] * 2 + [False, True]}, infeasible={0})
    (c,) = paired_comparisons(rows)
    assert c["comparison"] == "robust: re-planning vs open loop"
    # sample 0 is infeasible: 9 counted; 1-5 reached with re-planning only, 9 open loop only
    assert (c["samples"], c["only_first"], c["only_second"]) == (9, 5, 1)
    assert c["p_mcnemar"] == 0.21875  # two-sided exact binomial, 1 of 6


def test_two_planners_are_compared_with_replanning_and_a_missing_variant_is_skipped():
    rows = runs({("robust", True): [False] * 10, ("fewest", True): [True] * 9 + [False],
                 ("fewest", False): [False] * 10})
    got = {c["comparison"]: c for c in paired_comparisons(rows)}
    assert set(got) == {"fewest: re-planning vs open loop", "re-planning: robust vs fewest"}
    r = got["re-planning: robust vs fewest"]
    assert (r["only_first"], r["only_second"], r["p_mcnemar"]) == (0, 9, 2 * 0.5 ** 9)


def test_the_study_page_carries_the_paired_table(tmp_path):
    rows = runs({("robust", True): [True, False], ("robust", False): [False, False]})
    md, _ = write_study(rows, tmp_path, "header")
    text = md.read_text()
    assert "Paired on the same sampled robots:" in text
    assert paired_markdown(paired_comparisons(rows)) in text
    assert "| downhill | robust: re-planning vs open loop | 2 | 1 / 0 | 1 |" in text


def test_two_studies_of_the_same_robots_are_paired_per_goal_and_planner():
    first = runs({("robust", True): [True] * 6 + [False] * 4}, infeasible={9})
    second = runs({("robust", True): [True] * 2 + [False] * 4 + [True] * 3 + [False]},
                  infeasible={9})
    (r,) = between_studies(first, second)
    # sample 9 cannot stand in either: 9 counted; 2-5 reached by the first only, 6-8 the second
    assert (r["samples"], r["first"], r["second"]) == (9, 6, 5)
    assert (r["only_first"], r["only_second"], r["p_mcnemar"]) == (4, 3, 1.0)
    md = between_markdown([r], ("current", "v1-nested"))
    assert "| downhill | robust | yes | 9 | 6 / 5 | 4 / 3 | 1 |" in md
    assert ("Over the 1 row: the goal reached by 6 runs with current and 5 with v1-nested; current "
            "reaches more in 1 row, fewer in 0 rows, as many in 0 rows.") in md


def test_two_studies_of_different_robots_are_refused_with_the_reason():
    first = runs({("robust", True): [True] * 4}, infeasible={0})
    second = runs({("robust", True): [True] * 4}, infeasible={1})
    with pytest.raises(StudyMismatchError, match=r"first only \[0\], in the second only \[1\]"):
        between_studies(first, second)
    shorter = runs({("robust", True): [True] * 3}, infeasible={0})
    with pytest.raises(StudyMismatchError, match="ran 4 and 3 samples"):
        between_studies(first, shorter)


def test_navigate_compare_prints_the_table_and_refuses_a_file_that_is_not_a_study(tmp_path,
                                                                                   capsys):
    from tensegrity_eval.cli import main

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    (a / "navigation_runs.json").write_text(json.dumps(runs({("fewest", False): [True, False]})))
    (b / "navigation_runs.json").write_text(json.dumps(runs({("fewest", False): [True, True]})))
    assert main(["navigate-compare", str(a), str(b / "navigation_runs.json"), "--names",
                 "new,old", "--out", str(tmp_path / "cmp.md")]) == 0
    assert "| downhill | fewest | no | 2 | 1 / 2 | 0 / 1 | 1 |" in capsys.readouterr().out
    assert "the goal reached by 1 run with new and 2 with old" in (tmp_path / "cmp.md").read_text()
    (b / "navigation_runs.json").write_text('{"goal": "downhill"}')
    assert main(["navigate-compare", str(a), str(b)]) == 2
    assert "not a navigation study's runs" in capsys.readouterr().err
    assert main(["navigate-compare", str(a), str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    [],
    ["--model", "v1-nested", "--samples", "7", "--seed", "3", "--step-limit", "9"],
    ["--physics", "mujoco", "--planners", "robust,fewest", "--workers", "1", "--out", "x"],
])
def test_the_study_page_names_the_command_that_reruns_the_same_navigations(argv):
    import shlex

    from tensegrity_eval.cli import build_parser
    from tensegrity_eval.cli.navigate_study import study_command

    ran = build_parser().parse_args(["navigate-study", *argv])
    words = shlex.split(study_command(ran))
    assert words[0] == "tensegrity-eval"
    again = build_parser().parse_args(words[1:])
    for what in ("samples", "seed", "step_limit", "planners", "physics", "model"):
        assert getattr(again, what) == getattr(ran, what), what


def test_studies_of_other_planners_on_the_same_robots_join_into_one_paired_study():
    first = runs({("fewest", True): [True, False, True, False]}, infeasible={3})
    second = runs({("policy", True): [True, True, True, False]}, infeasible={3})
    rows = join_studies([first, second])
    assert len(rows) == 8
    (c,) = paired_comparisons(rows)  # paired across the parts, the infeasible sample left out
    assert c["comparison"] == "re-planning: fewest vs policy"
    assert (c["samples"], c["only_first"], c["only_second"]) == (3, 0, 1)


def test_a_planner_two_parts_ran_is_kept_once_when_it_navigated_the_same():
    first = runs({("fewest", True): [True, False]})
    first[1]["reason"] = "no plan from TC-1: (20001 states searched in 8 s, the closest 0.2 m)"
    again = [{**r, "plan_cpu_s": 9.0,  # another machine's CPU and search time: not outcomes
              "reason": r["reason"].replace("in 8 s", "in 10.5 s")} for r in first]
    rows = join_studies([first, again + runs({("policy", True): [True, True]})])
    assert [(r["objective"], r["sample"]) for r in rows] == \
        [("fewest", 0), ("fewest", 1), ("policy", 0), ("policy", 1)]
    assert rows[0]["plan_cpu_s"] == 9.0  # the first part's row, the CPU of the one that measured it
    assert "plan_cpu_s" not in first[0]  # the parts are not changed


def test_a_planner_that_navigated_otherwise_in_another_part_is_refused_with_the_sample():
    first = runs({("fewest", True): [True, False]})
    other = runs({("fewest", True): [True, True]})
    with pytest.raises(StudyMismatchError, match="fewest, re-planning, sample 1 navigated "
                                                 "otherwise than in an earlier part"):
        join_studies([first, other])
    with pytest.raises(StudyMismatchError, match=r"first only \[\], in the second only \[0\]"):
        join_studies([first, runs({("policy", True): [True, True]}, infeasible={0})])


def test_navigate_study_join_writes_one_page_naming_each_part_and_refuses_other_step_limits(
        tmp_path, capsys):
    from tensegrity_eval.cli import main

    for name, planner, limit, engine in (("a", "fewest", 30, "pybullet"),
                                         ("b", "policy", 30, "pybullet"),
                                         ("c", "robust", 40, "pybullet"),
                                         ("d", "robust", 30, "mujoco")):
        write_study(runs({(planner, True): [True, False]}), tmp_path / name,
                    f"Produced by `tensegrity-eval navigate-study --planners {planner}` at "
                    f"commit 0.1.0+{name * 7} (2 navigations on the in-process {engine} "
                    f"twin, 9 s on 2 processes; model transition_model.json). Goals 1 m from "
                    f"the start; at most {limit} gaits.")
    out = tmp_path / "joined"
    assert main(["navigate-study", "--join", str(tmp_path / "a"), str(tmp_path / "b"),
                 "--out", str(out)]) == 0
    page = (out / "navigation.md").read_text()
    assert page.startswith("# Long-distance rolling: fewest, policy\n")
    assert "1. Produced by `tensegrity-eval navigate-study --planners fewest` at commit " \
           "0.1.0+aaaaaaa" in page and "2. Produced by" in page and "0.1.0+bbbbbbb" in page
    assert "| downhill | re-planning: fewest vs policy | 2 | 0 / 0 | 1 |" in page
    assert main(["navigate-study", "--join", str(tmp_path / "a"), str(tmp_path / "c"),
                 "--out", str(tmp_path / "bad")]) == 2
    assert ("(30, pybullet, transition_model.json), (40, pybullet, transition_model.json)"
            in capsys.readouterr().err)
    assert main(["navigate-study", "--join", str(tmp_path / "a"), str(tmp_path / "d"),
                 "--out", str(tmp_path / "bad")]) == 2
    assert "(30, mujoco, transition_model.json)" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
