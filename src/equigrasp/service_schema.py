"""The JSON bodies of the grasp service (:mod:`equigrasp.service`), as pydantic models: they
are what ``/openapi.json`` documents and what the service parses requests with
(``GraspRequest.model_validate_json``: pydantic's own JSON parser, which refuses nesting deeper
than its recursion limit and integers over 4,300 digits as invalid JSON)."""

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from equigrasp.pretrained import DEFAULT_METHOD

# a request names only fields it has, with JSON's own types: no "judge": "yes", no "num": "4"
STRICT = ConfigDict(extra="forbid", strict=True)

# arrays validated up to their first bad element (one error, not one per element of a huge body),
# rows of the widths they may have (a body of one-number rows costs no more than a valid one)
Points = Annotated[list[Annotated[list[float], Field(min_length=3, max_length=6, fail_fast=True)]],
                   Field(fail_fast=True)]
Vertices = Annotated[list[Annotated[list[float], Field(min_length=3, max_length=3, fail_fast=True)]],
                     Field(fail_fast=True)]
Faces = Annotated[list[Annotated[list[int], Field(min_length=3, max_length=3, fail_fast=True)]],
                  Field(fail_fast=True)]


class Mesh(BaseModel):
    model_config = STRICT

    vertices: Vertices = Field(description="(V, 3) vertex positions, in `units`")
    faces: Faces = Field(description="(F, 3) vertex indices of triangles")


class GraspRequest(BaseModel):
    model_config = STRICT

    points: Points | None = Field(None, description="(N, 3) points or (N, 6) points + outward normals")
    mesh: Mesh | None = None
    object: str | None = Field(None, description="a built-in object id, e.g. primitives/sphere_r040")
    units: Literal["auto", "m", "cm", "mm"] = Field("auto", description="auto reads > 2 m across as mm")
    hand: str | None = Field(None, description="the hand; default: the model's (shadow for the shipped default)")
    method: str = Field(DEFAULT_METHOD, description="a registered method whose shipped model to use when no model is named")
    model: str | None = Field(None, description="a served model name (GET /v1/models); default <method>-<hand>")
    num: int = Field(64, ge=1, description="grasps; the server sets the most it takes (GET /health, 400 beyond)")
    seed: int = Field(0, ge=0, lt=2**63, description="the same body and seed give the same grasps")
    judge: bool = Field(False, description="run the MuJoCo shake test (mesh or object only)")
    judge_name: str = Field("shake", description="the judge that runs: shake (the shake test) or lift (the lift "
                                                 "test of parallel-jaw grasps)")
    preset: Literal["default", "dexgraspbench"] = "default"


class GraspOut(BaseModel):
    rotation: list[list[float]] = Field(description="R_object_root (3, 3)")
    translation: list[float] = Field(description="p_object_root (3,), m")
    joints: list[float] = Field(description="joint angles (rad) in joint_names order")
    score: float = Field(description="minus the grasp energy against the cloud; higher is better")
    success: bool | None = None
    penetration_mm: float | None = None


class GraspResponse(BaseModel):
    model: str
    hand: str
    object: str
    frame: str
    joint_names: list[str]
    notes: list[str]
    grasps: list[GraspOut]
    judge: dict | None
    seconds: dict[str, float]


class Error(BaseModel):
    error: str
