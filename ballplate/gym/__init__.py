"""The balance and bounce tasks as Gymnasium environments, for training a policy where controllers are judged.

Importing this package registers the ids (``gymnasium.make("ballplate/Balance-v0")``,
or ``gymnasium.make("ballplate.gym:ballplate/Balance-v0")`` without importing it first):

    ballplate/Balance-v0               the default plant (a real loop's latency and jitter)
    ballplate/BalanceRandomPlants-v0   a plant drawn from the tuning seeds at every reset
    ballplate/Bounce-v0                a steady bounce to an apex (30 mm unless ``apex_mm``) on the
                                       ``bounce`` rig profile: tilt and plate height as the action

Each takes ``observation="pixels"`` for the simulated OpenCV camera's frames instead of the estimate.

Needs the ``gym`` extra (``pip install 'ballplate[gym]'``).
"""

from __future__ import annotations

from ballplate.core.errors import BallplateError

try:
    import gymnasium
except ImportError:  # pragma: no cover - the extra is part of [dev]
    raise BallplateError("ballplate.gym needs gymnasium: pip install 'ballplate[gym]'") from None

from ballplate.gym.balance import BalanceEnv, EnvError, step_reward
from ballplate.gym.bounce import BounceEnv, hop_reward

BALANCE_ID = "ballplate/Balance-v0"
BALANCE_RANDOM_PLANTS_ID = "ballplate/BalanceRandomPlants-v0"
BOUNCE_ID = "ballplate/Bounce-v0"

__all__ = ["BalanceEnv", "BounceEnv", "EnvError", "step_reward", "hop_reward", "BALANCE_ID",
           "BALANCE_RANDOM_PLANTS_ID", "BOUNCE_ID"]

for _id, _entry, _kwargs in ((BALANCE_ID, "balance:BalanceEnv", {}),
                             (BALANCE_RANDOM_PLANTS_ID, "balance:BalanceEnv", {"plant": "random"}),
                             (BOUNCE_ID, "bounce:BounceEnv", {})):
    if _id not in gymnasium.registry:
        gymnasium.register(_id, entry_point=f"ballplate.gym.{_entry}", kwargs=_kwargs)
