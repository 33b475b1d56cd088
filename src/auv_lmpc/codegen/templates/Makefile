# Makefile of the generated LMPC package (scenario "@SCENARIO@").
#   make            liblmpc.a, liblmpc.so and example_main
#   make run        the closed loop: trajectory.csv and the step-time statistics
# DAQP @DAQP_VERSION@ is compiled in from its sources (daqp/src, MIT licence in daqp/LICENSE),
# so any C99 compiler builds it: e.g. make CC=aarch64-linux-gnu-gcc, or for a Cortex-M7
#   make CC=arm-none-eabi-gcc CFLAGS="-O2 -mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard -mthumb" liblmpc.a
CC ?= cc
AR ?= ar
# -O3 by default: the same bits as -O2 (-std=c99 forbids fused multiply-adds) and a faster
# step (docs/embedded.md); ARCH=-march=native tunes for the build machine (opt-in: the
# binary then runs on that CPU family only).
CFLAGS ?= -O3
ARCH ?=
WARN = -std=c99 -Wall -Wextra -Werror
# CasADi's generated file declares helpers and arguments it does not use, and DAQP built
# without PROFILING leaves a timing argument unused: those warnings are silenced for those
# files only.
CASADI_WARN = $(WARN) @CASADI_WARNING_FLAGS@
DAQP_WARN = $(WARN) @DAQP_WARNING_FLAGS@
DAQP_INC = -Idaqp/include
DAQP_OBJ = @DAQP_OBJECTS@
OBJ = lmpc.o lmpc_daqp.o lmpc_casadi.o $(DAQP_OBJ)

all: liblmpc.a liblmpc.so example_main

lmpc.o: lmpc.c lmpc.h lmpc_casadi.h
	$(CC) $(WARN) $(CFLAGS) $(ARCH) -fPIC $(DAQP_INC) -c lmpc.c -o $@
lmpc_daqp.o: lmpc_daqp.c lmpc_daqp.h
	$(CC) $(WARN) $(CFLAGS) $(ARCH) -fPIC $(DAQP_INC) -c lmpc_daqp.c -o $@
lmpc_casadi.o: lmpc_casadi.c lmpc_casadi.h lmpc_daqp.h
	$(CC) $(CASADI_WARN) $(CFLAGS) $(ARCH) -fPIC $(DAQP_INC) -c lmpc_casadi.c -o $@
daqp/src/%.o: daqp/src/%.c
	$(CC) $(DAQP_WARN) $(CFLAGS) $(ARCH) -fPIC $(DAQP_INC) -Idaqp/include/daqp -c $< -o $@

liblmpc.a: $(OBJ)
	$(AR) rcs $@ $(OBJ)
liblmpc.so: $(OBJ)
	$(CC) -shared $(OBJ) -lm -o $@
example_main: example_main.c liblmpc.a
	$(CC) $(WARN) $(CFLAGS) $(ARCH) $(DAQP_INC) example_main.c liblmpc.a -lm -o $@

run: example_main
	./example_main > trajectory.csv

clean:
	rm -f *.o $(DAQP_OBJ) liblmpc.a liblmpc.so example_main trajectory.csv

.PHONY: all run clean
