"""The command line's defaults and what it says before a long run."""
from toolkit.cli import _default_controllers, _projection, _scenarios, build_parser


def _plan(argv):
    args = build_parser().parse_args(["compare", *argv])
    scenarios = _scenarios(args)
    names = (_default_controllers(args.plant) if args.controllers is None
             else args.controllers.split(","))
    return scenarios, _projection(args.plant, names, scenarios, args.jobs)


def test_the_main_job_and_the_single_zone_defaults_need_no_warning():
    scenarios, said = _plan([])
    assert scenarios[0].days == 7 and said is None
    scenarios, said = _plan(["--plant", "single-zone"])
    assert scenarios[0].days == 0.25 and said is None      # one-minute steps: six hours


def test_a_long_run_is_announced_with_its_projection():
    _, said = _plan(["--plant", "single-zone", "--days", "7"])
    assert said.startswith("projected run time: about") and "10080 steps" in said
    assert "--days and --controllers shorten it" in said
    _, halved = _plan(["--plant", "single-zone", "--days", "7", "--jobs", "2"])
    minutes = [int(s.split("about ")[1].split(" min")[0]) for s in (said, halved)]
    assert minutes[1] < minutes[0]


def test_learning_controllers_are_named_as_not_projected():
    _, said = _plan(["--controllers", "pid,mbrl"])
    assert "mbrl: not projected" in said
