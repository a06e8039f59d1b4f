"""Response schemas of the API (what the OpenAPI document shows)."""
from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field, SerializationInfo, SerializerFunctionWrapHandler, field_serializer

from calib.result_document import ResultDocument

Status = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class Progress(BaseModel):
    stage: str | None = Field(None, description="pipeline stage: load, detect, solve, report, ...")
    done: int | None = None
    total: int | None = None


class JobError(BaseModel):
    code: str
    message: str
    detail: Any = None


class Links(BaseModel):
    self: str
    events: str
    report: str = Field(description="the HTML report; needs an API key (Authorization header), so a browser "
                        "cannot open it: GET report_link for a URL that does")
    report_link: str | None = Field(None, description="GET (with the API key) for {url, path, expires_at}: a "
                                    "signed, expiring report URL that opens in a browser without a key")
    models: list[str] = Field(default_factory=list, description="model downloads, one per camera (?format= for "
                              "opencv-yaml, ros, kalibr)")
    stereo: str | None = Field(None, description="stereo jobs: the rig download (?format=opencv-yaml|ros|kalibr)")


class JobResource(BaseModel):
    id: str
    status: Status
    mode: Literal["mono", "stereo"]
    input: Literal["images", "corners"]
    kind: Literal["calibration", "stereo_error_model", "selfcal"] = "calibration"
    parent_id: str | None = Field(None, description="the calibration a re-run or a follow-up job came from")
    station: str | None = None
    camera_serials: list[str] = Field(default_factory=list)
    attempts: int
    max_attempts: int
    progress: Progress
    created_at: str = Field(description="ISO 8601 UTC")
    updated_at: str
    started_at: str | None = None
    finished_at: str | None = None
    images: list[int] = Field(description="number of uploaded images per camera")
    config: dict[str, Any]
    error: JobError | None = None
    result: ResultDocument | dict[str, Any] | None = Field(
        None, description="the result document, once succeeded: a ResultDocument (docs/result_schema.md) for "
        "calibrations and re-runs; the stereo error model and self-calibration documents of those kinds")
    links: Links

    @field_serializer("result", mode="wrap")
    def _result_as_stored(self, v: Any, handler: SerializerFunctionWrapHandler, info: SerializationInfo,
                          ) -> ResultDocument | dict[str, Any] | None:
        # the document as the job stored it: no keys added for unset optional fields
        if isinstance(v, ResultDocument):
            return v.model_dump(mode="json", by_alias=True, exclude_unset=True)
        return handler(v)


class JobSummary(BaseModel):
    id: str
    status: Status
    mode: str
    kind: str = "calibration"
    station: str | None = None
    camera_serials: list[str] = Field(default_factory=list)
    attempts: int
    created_at: str
    updated_at: str
    finished_at: str | None = None
    verdict: Literal["pass", "fail"] | None = Field(None, description="succeeded jobs: the quality gates' verdict")
    error: JobError | None = None
    links: Links


class JobPage(BaseModel):
    items: list[JobSummary]
    next_cursor: str | None = Field(None, description="pass as ?cursor= for the next page; null on the last")


class Accepted(BaseModel):
    id: str
    status: Status


class Health(BaseModel):
    status: Literal["ok", "degraded"]
    workers: int
    schema_version: int
    problems: list[str] = []
