"""neupro-gym: semantic safety costs for simulated manipulation.

Importing the package is cheap: torch, MuJoCo and robosuite load only when a submodule that
needs them is imported (``neupro_gym.reasoning``, ``neupro_gym.envs``, ...) or when
``NeuproSafetyWrapper`` is first used. Importing it registers the wrapped safety tasks with
Gymnasium (``gymnasium.make("neupro_gym/CarryPastPerson-v0")``).
"""

__version__ = "0.1.0"


def __getattr__(name: str):
    if name == "NeuproSafetyWrapper":
        from neupro_gym.wrappers.safety import NeuproSafetyWrapper

        return NeuproSafetyWrapper
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _register() -> None:
    from neupro_gym.registration import register_tasks

    register_tasks()


_register()
