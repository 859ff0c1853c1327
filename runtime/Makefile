# Build a generated design with the Petal runtime, outside Python. From the repository root:
#   make -f runtime/Makefile GEN=generated/sarkar_kar_3x3/double
#   make -f runtime/Makefile GEN=generated/sarkar_kar_3x3/float OUT=build/float
# or from anywhere with -f path/to/runtime/Makefile (GEN and OUT are relative to where you
# call make; `make -C runtime GEN=../generated/...` works too). GEN is a folder written by
# `petal generate`; PREFIX is read from its <prefix>_model.c, and the real type from its
# petal_config.h (set REAL=float or REAL=double to force one; petal_config.h then is not read,
# and the runtime keeps its plain petal_* names instead of the folder's $(PREFIX)_petal_*, so
# two such libraries do not link into one program). Produces lib$(PREFIX).a and
# lib$(PREFIX).so in $(OUT) (default build/). A firmware project needs only:
#   CFLAGS += -I <generated dir>
#   SRCS   += <generated dir>/petal_stepper.c <generated dir>/<prefix>.c \
#             <generated dir>/<prefix>_model.c
RUNTIME := $(patsubst %/,%,$(dir $(abspath $(lastword $(MAKEFILE_LIST)))))
ifneq ($(MAKECMDGOALS),clean)
ifeq ($(strip $(GEN)),)
$(error GEN is not set: call `make -f runtime/Makefile GEN=generated/sarkar_kar_3x3/double` \
from the repository root, GEN being a folder written by `petal generate`)
endif
MODEL := $(wildcard $(GEN)/*_model.c)
ifneq ($(words $(MODEL)),1)
$(error GEN=$(GEN): expected one <prefix>_model.c there (a folder written by petal generate))
endif
endif
PREFIX ?= $(patsubst %_model.c,%,$(notdir $(MODEL)))
OUT ?= build
CC ?= cc
CFLAGS ?= -O2
WARN = -std=c99 -Wall -Wextra -Werror -pedantic -Wdouble-promotion
override CFLAGS += $(WARN) -ffp-contract=off -fPIC $(if $(REAL),-DPETAL_REAL=$(REAL)) \
                   -I$(RUNTIME) -I$(GEN)
SRCS = $(RUNTIME)/petal_stepper.c $(GEN)/$(PREFIX).c $(GEN)/$(PREFIX)_model.c
OBJS = $(patsubst %.c,$(OUT)/%.o,$(notdir $(SRCS)))

all: $(OUT)/lib$(PREFIX).a $(OUT)/lib$(PREFIX).so

$(OUT)/petal_stepper.o: $(RUNTIME)/petal_stepper.c $(RUNTIME)/petal.h | $(OUT)
	$(CC) $(CFLAGS) -c $< -o $@
$(OUT)/%.o: $(GEN)/%.c $(RUNTIME)/petal.h | $(OUT)
	$(CC) $(CFLAGS) -c $< -o $@
$(OUT)/lib$(PREFIX).a: $(OBJS)
	ar rcs $@ $^
$(OUT)/lib$(PREFIX).so: $(OBJS)
	$(CC) -shared -o $@ $^ -lm
$(OUT):
	mkdir -p $@
clean:
	rm -rf $(OUT)
.PHONY: all clean
