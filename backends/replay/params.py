"""The replay backend's parameters (`pickfsm replay` sets them; a mission file cannot run on a log)."""

from __future__ import annotations

from pydantic import Field, StrictBool

from pickfsm.params import Params


class ReplayBackendParams(Params):
    exact: StrictBool = Field(False, description="compare commands bit for bit, not within codec.TOLERANCES")
