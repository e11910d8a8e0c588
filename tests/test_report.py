"""The Markdown evaluation table of the model card."""

from planner.evaluation.report import markdown_table


def test_markdown_table_pairs_policy_and_greedy_per_suite():
    suites = [
        {"name": "free-8", "controller": "policy", "runs": 40, "success_rate": 1.0,
         "median_steps": 29.0, "time_ratio": 1.116, "collisions_per_step": 0.0, "replans": 0.0},
        {"name": "free-8", "controller": "greedy", "runs": 40, "success_rate": 0.975,
         "median_steps": 27.0, "time_ratio": 1.039, "collisions_per_step": 0.0, "replans": 0.0},
        {"name": "straight-R12-f10", "controller": "greedy", "runs": 10, "success_rate": 0.9,
         "median_steps": float("nan"), "time_ratio": None, "collisions_per_step": 1.5,
         "replans": 2.0},
    ]
    lines = markdown_table(suites).splitlines()
    assert len(lines) == 4
    assert lines[2] == ("| free-8 | 40 | 100% / 98% | 29 / 27 | 1.116 / 1.039 | 0.00 / 0.00 "
                        "| 0.00 / 0.00 |")
    # A suite run by one controller only shows a dash for the other; NaN and None too.
    assert lines[3] == ("| straight-R12-f10 | 10 | — / 90% | — / — | — / — | — / 1.50 "
                        "| — / 2.00 |")
