# pccodec — the two set-up commands are `make demo` and `make test`; each creates .venv on
# first use (and, as root, installs Debian's libusb-1.0-0, which open3d needs, and xvfb, under
# which the spc-play window test runs).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.pccodec-installed

.PHONY: demo test bench clean-cache clean-venv

$(STAMP): pyproject.toml
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing libusb-1.0-0 (needed by open3d)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null; \
	  else \
	    echo "warning: libusb-1.0-0 is missing and cannot be installed without root; open3d will not import (sudo apt-get install libusb-1.0-0)"; \
	  fi; \
	fi
	@if ! command -v Xvfb >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing xvfb (spc-play's window test runs under it)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq xvfb >/dev/null; \
	  else \
	    echo "warning: Xvfb is missing and cannot be installed without root; the spc-play window test will be skipped (sudo apt-get install xvfb)"; \
	  fi; \
	fi
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@touch $(STAMP)

demo: $(STAMP)
	$(PY) tools/demo.py

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) tools/bench_intra.py --frames 1:4

# numba's on-disk cache checks only the changed function's own file: after editing a module that
# kernels elsewhere call into, drop the cache.
clean-cache:
	find pccodec tests tools -name '*.nbi' -o -name '*.nbc' | xargs rm -f

clean-venv:
	rm -rf $(VENV)
