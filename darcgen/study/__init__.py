"""Case studies: the seed paper's hard-disk-drive VCM, end to end (:mod:`darcgen.study.vcm`)."""

from .vcm import configure_parser, main, run

__all__ = ["configure_parser", "main", "run"]
