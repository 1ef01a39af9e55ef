# lancio — quick start: `make demo`, then `make test`. Both install what is missing first (make deps).
SHELL := /bin/bash
PRESET ?= default
BUILD := build/$(PRESET)
JOBS ?= $(shell nproc)

# Debian packages the build and the tests need. Keep in sync with README.md. Open MPI is optional for the build
# (`lancio select` over MPI, host/select/README.md); here so that CI runs the MPI test.
DEPS := g++ cmake ninja-build pkg-config make \
        libeigen3-dev libode-dev libgtest-dev libgmock-dev libbenchmark-dev \
        libcli11-dev libtomlplusplus-dev libfmt-dev nlohmann-json3-dev libnlopt-cxx-dev libsodium-dev \
        user-mode-linux kmod can-utils iproute2 procps python3 \
        libopenmpi-dev openmpi-bin
# libFuzzer (make fuzz): clang and its runtime.
FUZZ_DEPS := clang libclang-rt-14-dev cmake ninja-build make libeigen3-dev
# Cross build for aarch64 (make cross-test): Debian's cross compilers, qemu-user to run the tests, GoogleTest
# sources (built for the target), and the header-only libraries the firmware uses.
CROSS_DEPS := g++-aarch64-linux-gnu qemu-user googletest cmake ninja-build pkg-config make \
              libeigen3-dev libcli11-dev libtomlplusplus-dev

.PHONY: all deps deps-cross deps-fuzz fuzz configure build test unit hil asan cross cross-test demo hil-demo format format-check clean

all: build

# Installs the missing packages with apt-get; when not root, prints the exact command and stops.
# $(call install-missing,NAME,PACKAGES)
define install-missing
	@missing=$$(for p in $(2); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -z "$$missing" ]; then echo "$(1): all $(words $(2)) packages present"; exit 0; fi; \
	echo "$(1): missing:" $$missing; \
	if [ "$$(id -u)" != 0 ]; then echo "$(1): run as root:  sudo apt-get install -y" $$missing; exit 1; fi; \
	export DEBIAN_FRONTEND=noninteractive; \
	apt-get update -q && apt-get install -y -q --no-install-recommends $$missing
endef

deps:
	$(call install-missing,deps,$(DEPS))

deps-cross:
	$(call install-missing,deps-cross,$(CROSS_DEPS))

configure: deps
	cmake --preset $(PRESET)

build: configure
	cmake --build --preset $(PRESET) -j $(JOBS)

# Every test: unit tests and HIL tests (label hil, each run through hil/with-vcan).
test: build
	ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS)

unit: build
	ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS) -LE hil

hil: build
	ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS) -L hil

asan:
	$(MAKE) PRESET=asan unit

# Cross build for aarch64 (preset aarch64: common, firmware, lancio-rt and their unit tests), tests under qemu-aarch64.
cross: deps-cross
	cmake --preset aarch64
	cmake --build --preset aarch64 -j $(JOBS)

cross-test: cross
	ctest --preset aarch64 -j $(JOBS)

# The main job on the HIL simulator (for now: a scripted arm motion through the protocol, in lockstep).
# The whole job on lancio-sim (babble, train, reach, throw, report): hil/demo/demo.sh, outputs in out/demo/.
demo: build
	hil/demo/demo.sh $(BUILD)

# The bus smoke demo of issue 2: a scripted motion through the board protocol, the palm path printed.
hil-demo: build
	hil/with-vcan $(BUILD)/hil/demo/lancio-hil-demo --sim $(BUILD)/hil/sim/lancio-sim

format:
	git ls-files '*.cpp' '*.hpp' | xargs clang-format -i

format-check:
	git ls-files '*.cpp' '*.hpp' | xargs clang-format --dry-run --Werror

clean:
	rm -rf build

# libFuzzer targets for the plan, model and command parsers and the CAN decoder, FUZZ_SECONDS each. New inputs go
# to build/fuzz/corpus; the committed seeds (tests/fuzz/corpus) stay small.
FUZZ_SECONDS ?= 30
deps-fuzz:
	$(call install-missing,deps-fuzz,$(FUZZ_DEPS))

fuzz: deps-fuzz
	cmake --preset fuzz
	cmake --build --preset fuzz -j $(JOBS)
	@for t in plan model command can_decode; do \
	  mkdir -p build/fuzz/corpus/$$t; echo "fuzz: $$t for $(FUZZ_SECONDS) s"; \
	  build/fuzz/tests/fuzz/$${t}_fuzz -max_total_time=$(FUZZ_SECONDS) -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
	    -artifact_prefix=build/fuzz/$${t}- build/fuzz/corpus/$$t tests/fuzz/corpus/$$t > build/fuzz/$$t.log 2>&1 \
	    || { tail -n 40 build/fuzz/$$t.log; echo "fuzz: $$t FAILED (log: build/fuzz/$$t.log)"; exit 1; }; \
	  grep -E '^(Done|stat::number_of_executed_units|stat::new_units_added)' build/fuzz/$$t.log; \
	done
