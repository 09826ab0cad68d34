"""One table names the controllers; a user's controller needs one file and no registration."""

from pathlib import Path

import pytest

from controllers import registry


def test_every_builtin_and_checkpoint_folder_resolves_to_a_controller():
    from controllers.eco_policy.policy import checkpoints_for

    ppo = str(checkpoints_for("ppo")[0])
    for name in registry.available():
        controller = registry.resolve(name, **({"checkpoint": ppo} if name == "policy" else {}))
        assert controller.command_mode in ("torque", "position") and controller.control_period_s > 0, name
    assert {"mpc", "ppo", "eco", "stand", "wbc_balance"} <= set(registry.available())
    assert "probes" not in registry.available()  # seeds not chosen and probe runs are no controllers
    with pytest.raises(registry.ControllerError, match="no checkpoint given"):
        registry.resolve("policy")


def test_a_module_path_names_a_users_controller_and_bad_names_are_one_line_errors():
    controller = registry.resolve("controllers.basic:StandController")
    assert type(controller).__name__ == "StandController"
    for bad in ("nope", "controllers.basic:Nope", "no_such_module:X"):
        with pytest.raises(registry.ControllerError) as exc:
            registry.resolve(bad)
        assert len(str(exc.value).splitlines()) == 1


CKPT = "controllers/eco_policy/checkpoints/{}/checkpoint.pt"


@pytest.mark.parametrize("folder, kind", [("eco/v0.30", "eco"), ("ppo/v0.30", "ppo"), ("student/v1", "student")])
def test_any_label_names_a_checkpoint_whose_kind_is_read_from_the_file(folder, kind):
    path = CKPT.format(folder)
    assert registry.checkpoint_kind(path) == kind
    assert registry.split_label(f"my run={path}") == ("my run", path)
    controller = registry.resolve(f"my run={path}")
    assert controller.name == "my run" and controller.command_mode == "position"
    assert registry.split_label("mpc") == ("mpc", None)


@pytest.mark.parametrize("name, message", [
    ("a=no/such/checkpoint.pt", "checkpoint no/such/checkpoint.pt of 'a' does not exist"),
    ("a=controllers", "is a folder; give the checkpoint.pt file"),
    ("=" + CKPT.format("eco/v0.30"), "needs a label and a checkpoint path"),
    ("a=", "needs a label and a checkpoint path"),
    ("a=README.md", "is unreadable or corrupt"),
])
def test_a_bad_label_or_checkpoint_is_a_one_line_error(name, message):
    with pytest.raises(registry.ControllerError, match=message) as exc:
        registry.resolve(name)
    assert len(str(exc.value).splitlines()) == 1


def test_of_checkpoints_for_the_same_speeds_the_newest_runs(tmp_path):
    import shutil

    from controllers.eco_policy.policy import PolicyController

    paths = []
    for tag in ("v0.30", "v0.40"):
        (tmp_path / tag).mkdir()
        paths.append(shutil.copy(CKPT.format("eco/v0.30"), tmp_path / tag / "checkpoint.pt"))
    ctrl = PolicyController("eco", checkpoints=sorted(map(Path, paths)))
    assert ctrl.path.parent.name == "v0.40"
    ctrl._select(0.15)
    assert ctrl.path.parent.name == "v0.40"
