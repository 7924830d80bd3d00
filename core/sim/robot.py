"""Which of the real robot's effects a run models (paper 6.2 and 7): the robot presets.

The paper's real robot scored about 60% where simulation scored about 80%, and it names
why: the ball's off-centre weight sends it "towards unpredictable directions" (the main
reason), the image noise, with a transmitter whose garbage frames can last two or more
time steps, and two frames of sensor delay; and its robot is a hand-built car whose two
wheels need not be equal (R_r, R_l in Eqn 9). ``ideal`` models none of them, ``real``
all of them (with the camera image as the sensor), and each other preset exactly one,
so each effect can be measured alone. The sizes are ``core.params.RobotParams``.
"""
from __future__ import annotations

from dataclasses import dataclass

from core.params import Params

ROBOTS = ("ideal", "real", "image", "noise", "delay", "eccentric-ball", "wheels")


@dataclass(frozen=True)
class RobotModel:
    """The effects a preset switches on; the perception ones are applied by make_mapper, the
    physical ones by World."""

    name: str = "ideal"
    image: bool = False               # map the camera image (vision mapper), not the exact projection
    noise: bool = False               # the paper's image noise, with persistent transmitter errors
    transmitter_persist: float = 0.0  # probability a garbage frame is followed by another
    delay_frames: int = 0             # sensor delay, frames
    eccentric_turn: float = 0.0       # std of the rolling ball's random turn per step, rad
    wheel_mismatch: float = 0.0       # relative difference of the wheel radii

    @property
    def physical(self) -> bool:
        return bool(self.eccentric_turn or self.wheel_mismatch)


def robot_model(name: str = "ideal", params: Params | None = None) -> RobotModel:
    """The preset by name (``ROBOTS``), sized by ``params.robot``."""
    if name not in ROBOTS:
        raise ValueError(f"robot must be one of {', '.join(ROBOTS)}")
    rp = (params or Params()).robot
    everything = name == "real"
    return RobotModel(
        name=name,
        image=everything or name == "image",
        noise=everything or name == "noise",
        transmitter_persist=rp.transmitter_persist if everything or name == "noise" else 0.0,
        delay_frames=rp.delay_frames if everything or name == "delay" else 0,
        eccentric_turn=rp.eccentric_turn if everything or name == "eccentric-ball" else 0.0,
        wheel_mismatch=rp.wheel_mismatch if everything or name == "wheels" else 0.0,
    )
