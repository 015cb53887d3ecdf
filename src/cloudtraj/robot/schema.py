"""Pydantic schema of a robot file (YAML). See ``data/irb6640.yaml`` for a commented example."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Vec3 = tuple[float, float, float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class BoxSpec(_Strict):
    center: Vec3
    size: Vec3

    @field_validator("size")
    @classmethod
    def _positive(cls, v: Vec3) -> Vec3:
        if min(v) <= 0:
            raise ValueError("every box size must be > 0 m")
        return v


class CylinderSpec(_Strict):
    center: Vec3
    radius: float = Field(gt=0)
    length: float = Field(gt=0)
    axis: Literal["x", "y", "z"] = "z"


class Primitive(_Strict):
    """One solid: exactly one of ``box`` or ``cylinder``."""

    box: BoxSpec | None = None
    cylinder: CylinderSpec | None = None

    @model_validator(mode="after")
    def _one(self) -> Primitive:
        if (self.box is None) == (self.cylinder is None):
            raise ValueError("give exactly one of 'box' or 'cylinder'")
        return self


class LinkSpec(_Strict):
    name: str
    mass: float = Field(default=0.0, ge=0)
    com: Vec3 | None = None
    inertia: tuple[Vec3, Vec3, Vec3] | None = None
    geometry: list[Primitive] = []


class DHSpec(_Strict):
    d: list[float]
    a: list[float]
    alpha: list[float]
    theta_offset: list[float] | None = None
    sign: list[float] | None = None

    @model_validator(mode="after")
    def _lengths(self) -> DHSpec:
        n = len(self.d)
        for name in ("a", "alpha", "theta_offset", "sign"):
            v = getattr(self, name)
            if v is not None and len(v) != n:
                raise ValueError(f"DH table '{name}' has {len(v)} entries, 'd' has {n}")
        if self.sign is not None and any(s not in (1.0, -1.0) for s in self.sign):
            raise ValueError("DH 'sign' entries must be +1 or -1")
        return self


class OPWSpec(_Strict):
    a1: float
    a2: float
    b: float
    c1: float
    c2: float
    c3: float
    c4: float
    offsets: list[float] = [0.0] * 6
    signs: list[float] = [1.0] * 6


class KinematicsSpec(_Strict):
    dh: DHSpec
    opw: OPWSpec | None = None


class LimitsSpec(_Strict):
    position: list[tuple[float, float]]
    velocity: list[float]
    acceleration: list[float]
    torque: list[float]


class BalancerSpec(_Strict):
    joint: int = Field(default=2, ge=1)
    k_Nm: float = Field(default=0.0, ge=0)


class PayloadSpec(_Strict):
    mass: float = Field(default=0.0, ge=0)
    com: Vec3 = (0.0, 0.0, 0.0)
    inertia: tuple[Vec3, Vec3, Vec3] | None = None


class RobotSpec(_Strict):
    name: str
    joint_names: list[str] | None = None
    kinematics: KinematicsSpec
    limits: LimitsSpec
    balancer: BalancerSpec | None = None
    payload: PayloadSpec | None = None
    links: list[LinkSpec] = []
