"""One YAML for the whole pipeline: every stage's options under its own key.

    bridgescan config show            # the defaults, as YAML
    bridgescan process LOG --config pipeline.yaml

A file may hold any subset; what it leaves out keeps its default. Each section
is the stage package's own config model (vio.VioOptions, slam.SlamConfig,
deepinspect DetectConfig, registration.RegistrationConfig, flight.FlightConfig).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError


def _vio_options() -> Any:
    from vio import VioOptions

    return VioOptions()


def _slam_config() -> Any:
    from slam import SlamConfig

    return SlamConfig()


# Detection and registration use every n-th stereo frame: at 20 Hz and inspection speeds (<= 1 m/s)
# neighbouring frames are near duplicates, and a place on the surface is still seen in many views
# (the vote averages them). Both stages take the same frames, so every registered view has its windows.
FRAME_STEP = 4


def _detect_config() -> Any:
    from deepinspect.config import DetectConfig

    return DetectConfig(frame_step=FRAME_STEP)


def _registration_config() -> Any:
    from registration import RegistrationConfig

    cfg = RegistrationConfig()
    return cfg.model_copy(update={"depth": cfg.depth.model_copy(update={"frame_step": FRAME_STEP})})


def _flight_config() -> Any:
    from flight import FlightConfig

    return FlightConfig()


class StagesConfig(BaseModel):
    """Which optional stages run."""

    model_config = ConfigDict(extra="forbid")
    slam: bool = True  # loop closure; off: registration uses the VIO trajectory
    review: bool = True  # the Rerun recording
    report: bool = True  # the HTML report
    evaluate: bool = True  # against ground truth, when the log has it


class PipelineConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True)

    stages: StagesConfig = Field(default_factory=StagesConfig)
    model: Path | None = (
        None  # classifier file; None: a trained model in the output folder, else the shipped one
    )
    vio: Any = Field(default_factory=_vio_options)
    slam: Any = Field(default_factory=_slam_config)
    detect: Any = Field(default_factory=_detect_config)
    registration: Any = Field(default_factory=_registration_config)
    flight: Any = Field(default_factory=_flight_config)

    @classmethod
    def from_dict(cls, data: dict, source: str = "config") -> PipelineConfig:
        """Sections are validated by their own models, so errors name the section and field."""
        from deepinspect.config import DetectConfig
        from flight import FlightConfig
        from registration import RegistrationConfig
        from slam import SlamConfig
        from vio import VioOptions

        models = {
            "vio": VioOptions,
            "slam": SlamConfig,
            "detect": DetectConfig,
            "registration": RegistrationConfig,
            "flight": FlightConfig,
        }
        unknown = set(data) - set(cls.model_fields)
        if unknown:
            raise ValueError(
                f"{source}: unknown section(s) {sorted(unknown)}; known: {sorted(cls.model_fields)}"
            )
        values: dict[str, Any] = {}
        defaults = cls()
        for key, value in data.items():
            if key in models:
                if value is not None and not isinstance(value, dict):
                    raise ValueError(f"{source}: section '{key}' must be a mapping")
                try:  # the file's fields over the pipeline's defaults for that section
                    values[key] = models[key].model_validate(_merged(defaults.section(key), value or {}))
                except ValidationError as exc:
                    raise ValueError(f"{source}: section '{key}': {exc}") from exc
            else:
                values[key] = value
        try:
            return cls.model_validate(values)
        except ValidationError as exc:
            raise ValueError(f"{source}: {exc}") from exc

    @classmethod
    def from_yaml(cls, path: Path | str | None) -> PipelineConfig:
        if path is None:
            return cls()
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except OSError as exc:
            raise ValueError(f"{path}: cannot read pipeline config ({exc.strerror})") from exc
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not valid YAML: {exc}") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping of sections")
        return cls.from_dict(data, str(path))

    def to_dict(self) -> dict:
        out: dict[str, Any] = {}
        for key in type(self).model_fields:
            value = getattr(self, key)
            out[key] = value.model_dump(mode="json") if isinstance(value, BaseModel) else _plain(value)
        return out

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def section(self, key: str) -> dict:
        """One section as plain data (for stage fingerprints)."""
        return self.to_dict()[key]


def _merged(base: dict, over: dict) -> dict:
    """`over` on top of `base`, recursively for nested mappings."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _plain(value: Any) -> Any:
    return str(value) if isinstance(value, Path) else value
