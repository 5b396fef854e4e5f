"""`eqtrack robustness` (issue 15 §4) on a tiny protocol: the JSON has evaluate's fields per set and sweep point,
a set's numbers are exactly `eqtrack evaluate --plant`'s, the plot is written, bad input exits 2."""

from __future__ import annotations

import json

import pytest

from eqtrack_ros.evaluation import protocol as evaluate
from eqtrack_ros.cli import main
from eqtrack_ros.controllers import make_controller
from eqtrack_ros.evaluation import robustness as rb
from eqtrack_ros.plants.model import check_model
from eqtrack_ros.systems import make_system

TINY = ["--trajectories", "2", "--duration", "1"]


def test_robustness_cli_writes_the_fields_and_the_plot(tmp_path, capsys):
    js, plots = tmp_path / "r.json", tmp_path / "plots"
    rc = main(["robustness", "--system", "particle", *TINY, "--best-seed", "--axis", "delay", "--axis", "wind",
               "--set", "nominal", "--set", "realistic", "--json", str(js), "--plots", str(plots), "--quiet"])
    assert rc == 0
    out = json.loads(js.read_text())
    labels = {"policy:tr3xr3", "pd"}
    assert set(out["controllers"]) == labels
    assert set(out["sets"]) == {"nominal", "realistic"}
    for per in out["sets"].values():
        assert set(per) == labels
        for r in per.values():
            assert {"rms", "rms_settled", "diverged"} <= set(r)
            assert "position_cm" in r["rms"]
    for axis in ("delay", "wind"):
        sw = out["sweeps"][axis]
        assert sw["values"] == list(rb.axis_values(make_system("particle"), axis))
        for rows in sw["results"].values():
            assert len(rows) == len(sw["values"]) and all("diverged" in r for r in rows)
        assert set(out["divergence_free"][axis]) == labels
    assert (plots / "robustness_particle.png").stat().st_size > 1000
    assert "| particle | realistic | pd |" in capsys.readouterr().out


def test_a_set_is_exactly_the_evaluate_protocol():
    system = make_system("astrobee")
    ctrl = make_controller(system)
    res = rb.run(system, [rb.analytic(system, n=2, duration=1.0, seed=0)], axes=[], sets=["realistic"],
                 log=lambda m: None)
    ev = evaluate.evaluate_controller(ctrl, n=2, duration=1.0, seed=0, plant="realistic").summary(timings=False)
    r = res["sets"]["realistic"]["geometric"]
    assert r["rms"] == ev["rms"] and r["rms_settled"] == ev["rms_settled"] and r["diverged"] == ev["diverged"]


@pytest.mark.parametrize("name", ["particle", "astrobee", "quadrotor"])
def test_every_sweep_point_is_a_valid_plant(name):
    system = make_system(name)
    for axis in rb.axes_for(system):
        values = rb.axis_values(system, axis)
        assert rb.NOMINAL_VALUE.get(axis, 0.0) in values
        for v in values:
            check_model(rb.axis_model(system, axis, v), system, f"{axis}={v}")
        assert rb.axis_model(system, axis, rb.NOMINAL_VALUE.get(axis, 0.0)).is_nominal
    assert ("inertia" in rb.axes_for(system)) == system.has_attitude


def test_divergence_free_range():
    v = [0.0, 0.5, 1.0, 2.0, 3.0]
    assert rb.divergence_free_range(v, [False, False, False, True, False], 0.0) == [0.0, 1.0]
    assert rb.divergence_free_range(v, [False] * 5, 0.0) == [0.0, 3.0]
    assert rb.divergence_free_range(v, [True, False, False, False, False], 0.0) is None
    assert rb.divergence_free_range([0.7, 1.0, 1.3], [True, False, True], 1.0) == [1.0, 1.0]


@pytest.mark.parametrize("extra, message", [
    (["--axis", "wobble"], "unknown axis 'wobble'"),
    (["--axis", "inertia"], "'inertia' does not apply to particle"),
    (["--set", "realistik"], "unknown plant set 'realistik'"),
    (["--trajectories", "0"], "--trajectories must be an integer >= 1"),
    (["--duration", "0.001"], "--duration must be finite and at least one control period"),
    (["--variant", "tr3", "--policy", "x.json"], "either --variant or --policy"),
    (["--controller", "nope"], "nope"),
    (["--policy", "/nonexistent/p.json"], "p"),
])
def test_bad_input_exits_2(extra, message, capsys, tmp_path):
    rc = main(["robustness", "--system", "particle", "--trajectories", "1", "--duration", "1", "--no-sweeps",
               "--set", "nominal", "--quiet", *extra])
    assert rc == 2
    assert message in capsys.readouterr().err


def test_bad_output_path_exits_2(tmp_path, capsys):
    (tmp_path / "f").write_text("")
    rc = main(["robustness", "--system", "particle", *TINY, "--no-sweeps", "--set", "nominal", "--quiet",
               "--json", str(tmp_path / "f" / "r.json")])
    assert rc == 2
    assert "cannot write" in capsys.readouterr().err


def test_report_robustness_section(tmp_path):
    """`eqtrack report --robustness`: a section with the set table, the ranges and the plot (tiny protocol)."""
    from eqtrack_ros.evaluation import report

    lines = report._robustness_section(["particle"], {"n": 1, "duration": 1.0, "axes": ["delay"], "sets": ["nominal"]},
                                       tmp_path, rel=lambda p: str(p), log=lambda m: None)
    text = "\n".join(lines)
    assert "## Robustness" in text and "| particle | nominal | pd |" in text and "| particle | delay (periods) |" in text
    assert (tmp_path / "robustness_particle.png").is_file()
    assert json.loads((tmp_path / "robustness_particle.json").read_text())["system"] == "particle"


def test_report_robustness_section_adds_the_deployed_default_and_the_retuned_controller(tmp_path):
    """The quadrotor's deployed default (the robust policy) is another file than its full reduction's: both are
    evaluated, beside the analytic controller and its re-tuning for the realistic plant."""
    from eqtrack_ros.evaluation import report
    from eqtrack_ros.policy import deployed_default

    report._robustness_section(["quadrotor"], {"n": 1, "duration": 1.0, "axes": [], "sets": ["realistic"]},
                               tmp_path, rel=lambda p: str(p), log=lambda m: None)
    res = json.loads((tmp_path / "robustness_quadrotor.json").read_text())
    deployed = deployed_default("quadrotor")
    labels = set(res["controllers"])
    assert labels == {"policy:se2xr", f"policy:{deployed.variant} (deployed: {deployed.policy})", "geometric",
                      "geometric_realistic"}
    assert res["controllers"][f"policy:{deployed.variant} (deployed: {deployed.policy})"]["source"].endswith(
        deployed.policy)
