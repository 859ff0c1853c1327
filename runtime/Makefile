# Build a generated design with the Petal runtime, outside Python.
#   make GEN=../generated/sarkar_kar_3x3/double PREFIX=sarkar_kar_3x3          (host, double)
#   make GEN=../generated/sarkar_kar_3x3/float PREFIX=sarkar_kar_3x3 REAL=float
# produces lib$(PREFIX).a and lib$(PREFIX).so in $(OUT). A firmware project needs only:
#   CFLAGS += -I runtime -I <generated dir> [-DPETAL_REAL=float]
#   SRCS   += runtime/petal_stepper.c <generated dir>/<prefix>.c <generated dir>/<prefix>_model.c
GEN ?= .
PREFIX ?= model
REAL ?= double
OUT ?= build
CC ?= cc
CFLAGS ?= -O2
WARN = -std=c99 -Wall -Wextra -Werror -pedantic -Wdouble-promotion
override CFLAGS += $(WARN) -ffp-contract=off -fPIC -DPETAL_REAL=$(REAL) -I. -I$(GEN)
SRCS = petal_stepper.c $(GEN)/$(PREFIX).c $(GEN)/$(PREFIX)_model.c
OBJS = $(patsubst %.c,$(OUT)/%.o,$(notdir $(SRCS)))

all: $(OUT)/lib$(PREFIX).a $(OUT)/lib$(PREFIX).so

$(OUT)/%.o: %.c petal.h | $(OUT)
	$(CC) $(CFLAGS) -c $< -o $@
$(OUT)/%.o: $(GEN)/%.c petal.h | $(OUT)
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
