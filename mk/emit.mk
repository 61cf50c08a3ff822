# Targets of the emitters (darcgen/emit); included from the top-level Makefile, which defines
# PYTHON and install.

FIRMWARE_BUILD ?= build/firmware
FIRMWARE_CFLAGS ?= -std=c99 -O2 -Wall -Wextra -Wpedantic -Werror -Wdouble-promotion

.PHONY: generate check-generated update-golden firmware-example

# Rewrite the committed designs under generated/ (vcm_k0, vcm_k1, vcm_k3, vcm_k1_float).
generate: install
	$(PYTHON) -m darcgen.cli.committed

# Fail, naming each file, when generated/ differs from what darcgen renders now.
check-generated: install
	$(PYTHON) -m darcgen.cli.committed --check

# Rewrite tests/golden/ from the current emitters (review the diff before committing).
update-golden: install
	DARCGEN_UPDATE_GOLDEN=1 $(PYTHON) -m pytest -q tests/test_emit_golden.py

# Build and run examples/firmware: float vcm_k1 with darcgen/cases/vcm_firmware.toml at 25 us.
firmware-example: install
	$(PYTHON) examples/firmware/make_plant.py --out $(FIRMWARE_BUILD)
	$(CC) $(FIRMWARE_CFLAGS) -I generated/vcm_k1_float -I $(FIRMWARE_BUILD) \
		-o $(FIRMWARE_BUILD)/vcm_seek examples/firmware/main.c \
		generated/vcm_k1_float/vcm_k1_float.c -lm
	$(FIRMWARE_BUILD)/vcm_seek
