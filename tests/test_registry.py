"""One table names the controllers; a user's controller needs one file and no registration."""

import pytest

from controllers import registry


def test_every_builtin_and_checkpoint_folder_resolves_to_a_controller():
    from controllers.eco_policy.policy import checkpoints_for

    ppo = str(checkpoints_for("ppo")[0])
    for name in registry.available():
        controller = registry.resolve(name, **({"checkpoint": ppo} if name == "policy" else {}))
        assert controller.command_mode in ("torque", "position") and controller.control_period_s > 0, name
    assert {"mpc", "ppo", "eco", "stand", "wbc_balance"} <= set(registry.available())
    with pytest.raises(registry.ControllerError, match="no checkpoint given"):
        registry.resolve("policy")


def test_a_module_path_names_a_users_controller_and_bad_names_are_one_line_errors():
    controller = registry.resolve("controllers.basic:StandController")
    assert type(controller).__name__ == "StandController"
    for bad in ("nope", "controllers.basic:Nope", "no_such_module:X"):
        with pytest.raises(registry.ControllerError) as exc:
            registry.resolve(bad)
        assert len(str(exc.value).splitlines()) == 1
