"""The navigation study's paired comparisons (navigation.md): each two variants on the same
sampled robots, the infeasible ones left out, with the exact McNemar test."""
from __future__ import annotations

from tensegrity_eval.planning.navigation import (paired_comparisons, paired_markdown,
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
