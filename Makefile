# essbench build. `make` builds the tool and the OpenMP plugin (and the CUDA
# plugin when nvcc is found); `make test`, `make demo`, `make bench-cpu`.
#   CUDA=0  skip the CUDA plugin     CUDA=1  a missing nvcc is an error
#   SAN=1   AddressSanitizer + UBSan build (use with BUILD=build-san)
#   PNG=0 / EXR=0  build without that image format

BUILD   ?= build
CC      ?= gcc
NVCC    ?= $(shell command -v nvcc 2>/dev/null || ls /usr/local/cuda/bin/nvcc 2>/dev/null)
VERSION := 0.1.0

OPT      := -O3
ifeq ($(SAN),1)
OPT      := -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=undefined
endif
WARN     := -Wall -Wextra -Werror
# EXTRA_CFLAGS / EXTRA_LDFLAGS point at libraries unpacked into a local prefix
# (the GPU machine has no Debian packages: see scripts/device-check.sh).
CFLAGS_BASE := -std=c11 -D_GNU_SOURCE $(OPT) $(WARN) -Iinclude -DESS_VERSION=\"$(VERSION)\" $(EXTRA_CFLAGS)
SAN_LDFLAGS := -fsanitize=address,undefined
LDFLAGS_BASE := $(if $(filter 1,$(SAN)),$(SAN_LDFLAGS)) $(EXTRA_LDFLAGS)

# Optional image libraries, found with pkg-config.
PNG ?= $(shell pkg-config --exists libpng 2>/dev/null && echo 1 || echo 0)
EXR ?= $(shell pkg-config --exists OpenEXR 2>/dev/null && test -f "$$(pkg-config --variable=includedir OpenEXR)/OpenEXR/openexr.h" && echo 1 || echo 0)
IMG_CFLAGS :=
IMG_LIBS   :=
ifeq ($(PNG),1)
IMG_CFLAGS += -DESS_HAVE_PNG $(shell pkg-config --cflags libpng)
IMG_LIBS   += $(shell pkg-config --libs libpng)
endif
ifeq ($(EXR),1)
IMG_CFLAGS += -DESS_HAVE_EXR $(shell pkg-config --cflags OpenEXR)
IMG_LIBS   += $(filter -L% -lOpenEXRCore%,$(shell pkg-config --libs OpenEXR))
endif

# CUDA plugin: on when nvcc exists unless CUDA=0; CUDA=1 insists.
ifeq ($(CUDA),0)
WANT_CUDA := 0
else ifeq ($(CUDA),1)
WANT_CUDA := 1
ifeq ($(NVCC),)
$(error CUDA=1 but nvcc was not found)
endif
else
WANT_CUDA := $(if $(NVCC),1,0)
endif
ifeq ($(SAN),1)
WANT_CUDA := 0
endif

CORE_SRC  := $(filter-out src/main.c,$(wildcard src/*.c))
CORE_OBJ  := $(CORE_SRC:src/%.c=$(BUILD)/obj/core/%.o)
OMP_SRC   := $(wildcard src/backend_omp/*.c)
OMP_OBJ   := $(OMP_SRC:src/backend_omp/%.c=$(BUILD)/obj/omp/%.o)
CUDA_SRC  := $(wildcard src/backend_cuda/*.cu)
TEST_SRC  := $(wildcard tests/test_*.c)
TEST_CXX  := $(wildcard tests/test_*.cc)
TEST_BIN  := $(TEST_SRC:tests/%.c=$(BUILD)/tests/%) $(TEST_CXX:tests/%.cc=$(BUILD)/tests/%)

BIN       := $(BUILD)/essbench
OMP_SO    := $(BUILD)/libessbench-omp.so
CUDA_SO   := $(BUILD)/libessbench-cuda.so
REPLAY    := $(BUILD)/warp-replay
TARGETS   := $(BIN) $(OMP_SO) $(REPLAY) $(if $(filter 1,$(WANT_CUDA)),$(if $(CUDA_SRC),$(CUDA_SO)))

.PHONY: all deps test unit-tests cli-tests demo bench-cpu clean
all: $(TARGETS)

$(BUILD)/obj/core/%.o: src/%.c $(wildcard include/essbench/*.h src/*.h)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS_BASE) $(IMG_CFLAGS) -fopenmp -c $< -o $@

$(BUILD)/libesscore.a: $(CORE_OBJ)
	@rm -f $@
	ar rcs $@ $^

$(BIN): $(BUILD)/obj/core/main.o $(BUILD)/libesscore.a
	$(CC) $(LDFLAGS_BASE) -fopenmp $^ -o $@ $(IMG_LIBS) -ldl -lm

# bench/warp-replay.c: the CUDA tree walks replayed on the CPU (its header).
$(REPLAY): bench/warp-replay.c $(BUILD)/libesscore.a $(wildcard include/essbench/*.h)
	$(CC) $(CFLAGS_BASE) $(LDFLAGS_BASE) $< $(BUILD)/libesscore.a -o $@ -lm

$(BUILD)/obj/omp/%.o: src/backend_omp/%.c $(wildcard include/essbench/*.h src/backend_omp/*.h)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS_BASE) -fopenmp -fPIC -fvisibility=hidden -c $< -o $@

$(OMP_SO): $(OMP_OBJ)
	$(CC) $(LDFLAGS_BASE) -shared -fopenmp $^ -o $@ -lm

# sm_90 machine code for Hopper plus PTX of the oldest architecture CUDA 13
# accepts (compute_75), which the driver JIT-compiles for anything newer.
# The runtime is linked statically and only the entry symbol is exported.
NVCC_FLAGS := -O3 -std=c++17 -Iinclude -Xcompiler -fPIC,-fvisibility=hidden,-Wall,-Wextra,-Werror \
              -Werror all-warnings \
              -gencode arch=compute_90,code=sm_90 -gencode arch=compute_75,code=compute_75
# One object per source, so that make -j compiles them in parallel (each
# .cu is a whole program for the device: no relocatable device code).
CUDA_OBJ  := $(CUDA_SRC:src/backend_cuda/%.cu=$(BUILD)/obj/cuda/%.o)
$(BUILD)/obj/cuda/%.o: src/backend_cuda/%.cu $(wildcard include/essbench/*.h src/backend_cuda/*.cuh)
	@mkdir -p $(dir $@)
	$(NVCC) $(NVCC_FLAGS) -c $< -o $@
$(CUDA_SO): $(CUDA_OBJ) src/backend_cuda/exports.map
	@mkdir -p $(dir $@)
	$(NVCC) $(NVCC_FLAGS) -shared -cudart static $(CUDA_OBJ) -o $@ \
	    -Xlinker --version-script=src/backend_cuda/exports.map

# Some tests compile backend sources in directly (white-box tests of a unit).
$(BUILD)/tests/%: tests/%.c $(BUILD)/libesscore.a $(wildcard tests/*.h src/backend_omp/*.c src/backend_omp/*.h)
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS_BASE) $(IMG_CFLAGS) -Wno-unused-parameter -fopenmp $< -o $@ $(BUILD)/libesscore.a \
	    $(LDFLAGS_BASE) $(IMG_LIBS) -lcmocka -ldl -lm

# C++ tests: CUDA device code compiled for the host (tests/test_tree_walk.cc);
# no contraction, so the float operations are the device's _rn ones. The
# device code leaves a slab test's outputs unset on a miss, which g++ -O3
# cannot follow (maybe-uninitialized), and carries nvcc's #pragma unroll.
$(BUILD)/tests/%: tests/%.cc $(wildcard include/essbench/*.h src/backend_cuda/*.cuh)
	@mkdir -p $(dir $@)
	$(CXX) -std=c++20 $(OPT) $(WARN) -Wno-unknown-pragmas -Wno-maybe-uninitialized -ffp-contract=off -Iinclude \
	    $(EXTRA_CFLAGS) $< -o $@ \
	    $(LDFLAGS_BASE) -lcmocka -pthread

deps:
	@scripts/install-deps.sh

# Unit tests (cmocka, one binary per unit) then end-to-end CLI scripts.
test: deps
	@$(MAKE) --no-print-directory all $(TEST_BIN)
	@BUILD=$(BUILD) tests/run.sh $(TEST_BIN)

demo: deps
	@$(MAKE) --no-print-directory all
	@BUILD=$(BUILD) scripts/demo.sh

bench-cpu: deps
	@$(MAKE) --no-print-directory all
	@BUILD=$(BUILD) bench/cpu.sh

clean:
	rm -rf build build-san out
