"""The block registry: built-in blocks plus those of installed plugins.

Plugins register classes under the entry-point group ``auvrig.blocks``
(``name = "package.module:Class"``); the name must equal the class's
``type_name``. A model file names block types only, never code.
"""

from __future__ import annotations

from functools import lru_cache
from importlib.metadata import entry_points

from ..errors import ModelError
from ..plugins import load_registry
from .actuators import Amplifier, DcMotor, FinServo, Propeller, Thruster
from .base import Block, BlockContext, Port
from .controllers import HeadingAutopilot, LqrFin, Pid, SlidingModeFin
from .guidance import LosGuidance
from .mathblocks import (
    Convert,
    EncoderSpeed,
    Gain,
    Saturation,
    Selector,
    Sum,
    Switch,
    UnitDelay,
)
from .mission import ObstacleAvoidance
from .plant import Auv3Dof
from .sensors import Altimeter, Compass, Encoder, Health, Sensor
from .sources import Chirp, Constant, Disturbance, Prbs, Ramp, Sine, Step

BUILTINS: tuple[type[Block], ...] = (
    Auv3Dof, Thruster, Propeller, FinServo, Amplifier, DcMotor,
    Compass, Altimeter, Encoder, Sensor, Health,
    Pid, SlidingModeFin, LqrFin, HeadingAutopilot,
    ObstacleAvoidance, LosGuidance,
    Constant, Step, Ramp, Sine, Chirp, Prbs, Disturbance,
    Gain, Convert, Sum, Saturation, Selector, Switch, UnitDelay, EncoderSpeed,
)

ENTRY_POINT_GROUP = "auvrig.blocks"


_BROKEN_PLUGINS: dict[str, str] = {}


@lru_cache(maxsize=1)
def registry() -> dict[str, type[Block]]:
    """Every block type by name: built-ins, then plugins (which may not shadow a built-in).

    A plugin that fails to load is left out (and named when a model asks for
    it), so one broken package does not take the built-ins down with it.
    """
    return load_registry(entry_points(group=ENTRY_POINT_GROUP), Block, BUILTINS,
                         _BROKEN_PLUGINS)


def block_type(name: str) -> type[Block]:
    try:
        return registry()[name]
    except KeyError:
        why = _BROKEN_PLUGINS.get(name)
        raise ModelError(f"unknown block type '{name}'"
                         + (f" (plugin {why})" if why else "")) from None



__all__ = ["Block", "BlockContext", "Port", "registry", "block_type", "BUILTINS"]
