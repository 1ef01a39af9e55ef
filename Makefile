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
# Debian packages (make package): dpkg-dev (dpkg-shlibdeps) and file compute the Depends, lintian checks the .debs,
# binutils (readelf) and systemd (systemd-analyze verify) serve their tests. The arm64 package's Depends come from
# the arm64 libraries' symbols files: Debian multiarch (architecture arm64, added by deps-package) with libc6:arm64,
# libstdc++6:arm64 and libgcc-s1:arm64, which also run the packaged arm64 binary under qemu-aarch64.
PACKAGE_ARCHS := arm64
PACKAGE_DEPS := dpkg-dev file lintian binutils systemd libc6:arm64 libstdc++6:arm64 libgcc-s1:arm64

.PHONY: all deps deps-cross deps-fuzz deps-package deps-format deps-graph fuzz configure build test unit hil asan cross cross-test \
        package package-test demo hil-demo format format-check graph-configure graph graph-check clean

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

# Debian multiarch: packages of another architecture (libc6:arm64) install once dpkg knows the architecture.
# $(call add-architectures,NAME,ARCHS)
define add-architectures
	@for a in $(2); do \
	  dpkg --print-foreign-architectures | grep -qx $$a && continue; \
	  if [ "$$(id -u)" != 0 ]; then echo "$(1): run as root:  sudo dpkg --add-architecture $$a"; exit 1; fi; \
	  echo "$(1): dpkg --add-architecture $$a"; dpkg --add-architecture $$a || exit 1; \
	done
endef

deps:
	$(call install-missing,deps,$(DEPS))

deps-cross:
	$(call install-missing,deps-cross,$(CROSS_DEPS))

# The formatter the committed .clang-format is written for (Debian 12: clang-format 14).
deps-format:
	$(call install-missing,deps-format,clang-format)

deps-package:
	$(call add-architectures,deps-package,$(PACKAGE_ARCHS))
	$(call install-missing,deps-package,$(PACKAGE_DEPS))

configure: deps
	cmake --preset $(PRESET)

build: configure
	cmake --build --preset $(PRESET) -j $(JOBS)

# Every test: unit tests and HIL tests (label hil, each run through hil/with-vcan); the package tests (label deb)
# need `make package` and run in `make package-test`.
test: build
	ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS) -LE '^deb$$'

unit: build
	ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS) -LE 'hil|^deb$$'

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

# .deb packages (packaging/, CPack): lancio-rt and lancio for this machine (amd64) from the default build,
# lancio-rt for arm64 from the cross build (the one cross-test builds), all into build/packages/.
PACKAGE_DIR := build/packages
package: deps-package build cross
	rm -rf $(PACKAGE_DIR)
	cpack --config $(BUILD)/CPackConfig.cmake -B $(PACKAGE_DIR)/cpack-$(PRESET)
	cpack --config build/aarch64/CPackConfig.cmake -B $(PACKAGE_DIR)/cpack-aarch64
	mv $(PACKAGE_DIR)/cpack-*/*.deb $(PACKAGE_DIR)/
	@ls -l $(PACKAGE_DIR)/*.deb

# The package tests (label deb, tests/packaging): contents, lintian, arm64 under qemu; as root also install,
# remove and upgrade on this machine (they clean up; not root: reported as skipped).
package-test: package
	@rc=0; ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS) -L '^deb$$' || rc=$$?; \
	grep -h '^SKIPPED:' $(BUILD)/Testing/Temporary/LastTest.log | sort -u; exit $$rc

# The main job on the HIL simulator (for now: a scripted arm motion through the protocol, in lockstep).
# The whole job on lancio-sim (babble, train, reach, throw, report): hil/demo/demo.sh, outputs in out/demo/.
demo: build
	hil/demo/demo.sh $(BUILD)

# The bus smoke demo: a scripted motion through the board protocol, the palm path printed.
hil-demo: build
	hil/with-vcan $(BUILD)/hil/demo/lancio-hil-demo --sim $(BUILD)/hil/sim/lancio-sim

format: deps-format
	git ls-files '*.cpp' '*.hpp' | xargs clang-format -i

# CI runs it: every C++ file as `make format` leaves it.
format-check: deps-format
	git ls-files '*.cpp' '*.hpp' | xargs clang-format --dry-run --Werror

clean:
	rm -rf build

# The dependency graph of lancio's CMake targets as the build sees it (docs/design.md, "Build targets"): a build tree
# of the product (no tests or benchmarks) in build/graph, `cmake --graphviz` plus the CMake file API's codemodel,
# filtered by cmake/target_graph.py into docs/graph/targets.dot and the Mermaid block of docs/design.md, and rendered
# to docs/graph/targets.svg when Graphviz is installed (deps-graph; without it the SVG is left as it was).
# graph-check changes nothing and fails when the committed .dot or Mermaid block differ from the build.
GRAPH_BUILD := build/graph
GRAPH_ARGS = --raw-dot $(GRAPH_BUILD)/cmake.dot --build $(GRAPH_BUILD) --out-dot docs/graph/targets.dot \
             --markdown docs/design.md --svg-link graph/targets.svg
deps-graph:
	$(call install-missing,deps-graph,graphviz)

graph-configure: deps
	@mkdir -p $(GRAPH_BUILD)/.cmake/api/v1/query && touch $(GRAPH_BUILD)/.cmake/api/v1/query/codemodel-v2
	@cmake -S . -B $(GRAPH_BUILD) -G Ninja -DLANCIO_BUILD_TESTS=OFF -DLANCIO_BUILD_BENCHMARKS=OFF \
	  --graphviz=$(GRAPH_BUILD)/cmake.dot > $(GRAPH_BUILD)/configure.log 2>&1 \
	  || { cat $(GRAPH_BUILD)/configure.log; echo "graph: configuring $(GRAPH_BUILD) failed"; exit 1; }

graph: graph-configure
	python3 cmake/target_graph.py $(GRAPH_ARGS)
	@$(MAKE) --no-print-directory deps-graph || echo "graph: no Graphviz: docs/graph/targets.svg not regenerated"
	@if command -v dot >/dev/null; then dot -Tsvg docs/graph/targets.dot -o docs/graph/targets.svg && \
	  echo "graph: docs/graph/targets.svg"; fi

graph-check: graph-configure
	python3 cmake/target_graph.py $(GRAPH_ARGS) --check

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
