"""The microbot command line (Typer). Each command lives in cli/commands/ (the package
``microbot.commands`` once installed) and calls the library."""

from __future__ import annotations

import typer

from microbot.commands.evaluate import evaluate
from microbot.commands.plan import plan
from microbot.commands.scene import scene
from microbot.commands.scenes import scenes
from microbot.commands.serve import serve
from microbot.commands.simulate import simulate
from microbot.commands.shortest_path import shortest_path
from microbot.commands.study import study
from microbot.commands.survey import survey
from microbot.commands.train import train

app = typer.Typer(
    name="microbot",
    help=(
        "Hierarchical planning for a self-propelled microrobot in 3D blood vessels crowded "
        "with red blood cells (Yang, Bevan & Li, Adv. Intell. Syst. 2022).\n\n"
        "Units everywhere: length a = robot radius = 0.5 µm; time τ = 1/D_r ≈ 2.04 s; "
        "speed a/τ. Every command takes --json; bad input exits with code 2."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
app.command("plan")(plan)
app.command("evaluate")(evaluate)
app.command("study")(study)
app.command("scene")(scene)
app.command("scenes")(scenes)
app.command("simulate")(simulate)
app.command("shortest-path")(shortest_path)
app.command("survey")(survey)
app.command("serve")(serve)
app.command("train")(train)


def main() -> None:  # pragma: no cover - console entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
