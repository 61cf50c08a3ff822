"""Case studies: the seed paper's hard-disk-drive VCM, end to end (:mod:`darcgen.study.vcm`)."""
