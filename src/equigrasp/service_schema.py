"""The JSON bodies of the grasp service (:mod:`equigrasp.service`), as pydantic models: they
are what ``/openapi.json`` documents and what FastAPI checks requests against."""

from typing import Literal

from pydantic import BaseModel, Field

from equigrasp.pretrained import DEFAULT_METHOD


class Mesh(BaseModel):
    vertices: list[list[float]] = Field(description="(V, 3) vertex positions, in `units`")
    faces: list[list[int]] = Field(description="(F, 3) vertex indices of triangles")


class GraspRequest(BaseModel):
    points: list[list[float]] | None = Field(None, description="(N, 3) points or (N, 6) points + outward normals")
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
