"""The adaptive-control hook (clone / merge / prune). The trainer calls `controller.step()` every
`train.control_every` iterations of the main stage; `NoControl` leaves the primitive set as it is.
A controller that changes the primitive count must rebuild the optimiser state it touches and
return True so that the trainer rebuilds its parameter groups."""
from __future__ import annotations


class NoControl:
    def step(self, trainer, iteration: int) -> bool:
        return False
