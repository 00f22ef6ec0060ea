"""The job model shared by the job store (service.store), the executors and the HTTP API.

One job is one :class:`Job`: what the store reads from its row and what the API answers (the
fields marked ``exclude`` -- the stored input, the cancel flag -- stay inside the server; the
``links`` are computed from the kind, the id and the state).

States: queued -> running -> succeeded | failed | cancelled; queued -> cancelled.
"""
from __future__ import annotations

from typing import Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, computed_field

State = Literal["queued", "running", "succeeded", "failed", "cancelled"]
Kind = Literal["plan", "stiffness_map", "simulation"]
RenderState = Literal["pending", "done", "failed"]  # a succeeded plan's plots and report
STATES: tuple[str, ...] = get_args(State)
FINAL_STATES: tuple[str, ...] = ("succeeded", "failed", "cancelled")

# where each kind of job lives in the API, and the artefact links of a succeeded job
RESOURCE: dict[str, str] = {"plan": "/v1/plans", "stiffness_map": "/v1/stiffness-maps",
                            "simulation": "/v1/simulations"}
_RESULT_LINKS: dict[str, dict[str, str]] = {
    "plan": {"trajectory": "trajectory", "metadata": "metadata", "report": "report"},
    "stiffness_map": {"map": "map.json", "plot": "map.png"},
    "simulation": {"result": "result"},
}


class ErrorBody(BaseModel):
    """The error of a failed request or job: ``{"code", "message", "field", "line"}``
    (service.errors.error_dict)."""

    model_config = ConfigDict(frozen=True)
    code: str
    message: str
    field: str | None = None
    line: int | None = None


class Job(BaseModel):
    """A snapshot of one job (times ISO 8601 UTC, progress 0..1 of the current stage's share)."""

    model_config = ConfigDict(frozen=True)
    id: str
    kind: Kind
    state: State
    progress: float = Field(ge=0.0, le=1.0)
    stage: str | None
    created_at: str | None
    started_at: str | None
    finished_at: str | None
    updated_at: str | None
    attempts: int
    summary: dict[str, Any] | None
    error: ErrorBody | None
    batch_id: str | None = None
    input: dict[str, Any] = Field(default_factory=dict, exclude=True)  # the request as stored
    cancel_requested: bool = Field(False, exclude=True)
    owner: str = Field("", exclude=True)  # SHA-256 of the submitting API key ("" when the server has none)
    claimed_by: str | None = Field(None, exclude=True)  # the server running it (service.executors.supervisor)
    render_state: RenderState | None = Field(
        None, description="A succeeded plan's plots and report, rendered after the job succeeded")

    @property
    def final(self) -> bool:
        return self.state in FINAL_STATES

    @computed_field  # type: ignore[prop-decorator]
    @property
    def file_name(self) -> str | None:
        """The name of the uploaded path file (a multipart ``file``, as sent; the web page's
        column), None for a JSON body."""
        path = self.input.get("path")
        name = path.get("filename") if isinstance(path, dict) else None
        return name if isinstance(name, str) else None

    @computed_field  # type: ignore[prop-decorator]
    @property
    def links(self) -> dict[str, str]:
        """``self`` and, once succeeded, the results of its kind."""
        base = f"{RESOURCE[self.kind]}/{self.id}"
        out = {"self": base}
        if self.state == "succeeded":
            out.update({k: f"{base}/{v}" for k, v in _RESULT_LINKS[self.kind].items()})
        return out
