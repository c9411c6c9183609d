# hde: the two commands are `make run` and `make test`; both set up whatever
# is missing first (idempotent; fetches only from Debian and PyPI into
# git-ignored folders).

CARGO      ?= cargo
PYTHON     ?= python3
ORT_DIR    := .deps/onnxruntime
ORT_LIB    := $(ORT_DIR)/libonnxruntime.so.1.31.1
HDE        := target/release/hde

.PHONY: all setup build run test lint unit integration clean distclean

all: build

## setup: system packages and the ONNX Runtime library
setup: .deps/system.stamp $(ORT_LIB)

.deps/system.stamp: tools/ensure-system.sh
	tools/ensure-system.sh
	@mkdir -p .deps && touch $@

$(ORT_LIB): tools/fetch-onnxruntime.sh
	PYTHON=$(PYTHON) tools/fetch-onnxruntime.sh $(ORT_DIR)

## build: the hde binary, examples and test binaries (release profile)
build: setup
	$(CARGO) build --release --workspace --bins --examples

## run: the whole pipeline on the embedded default (synthetic scene, bundled model)
run: build
	$(HDE) run

## test: formatting, lints and the whole test suite
test: build lint
	$(CARGO) test --release --workspace

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --workspace --all-targets -- -D warnings

clean:
	$(CARGO) clean

distclean: clean
	rm -rf .deps
