"""Controllers sharing the :class:`~auv_lmpc.controllers.base.Controller` interface."""

from auv_lmpc.controllers.base import Controller, ControlStep, StepStatus

__all__ = ["ControlStep", "Controller", "StepStatus"]
