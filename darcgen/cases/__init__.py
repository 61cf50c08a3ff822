"""Case files: bring your own plant as TOML (:mod:`~darcgen.cases.schema`), get its numbers in
internal units (:mod:`~darcgen.cases.model`) and its closed-loop runs
(:mod:`~darcgen.cases.runs`)."""

from .model import Case, Model, Reference, parameters
from .schema import CASES_DIR, load, parse
from .units import UNITS

__all__ = ["CASES_DIR", "UNITS", "Case", "Model", "Reference", "load", "parameters", "parse"]
