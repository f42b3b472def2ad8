# Two commands on a fresh Debian/Ubuntu machine with Python >= 3.11:
#   make demo   set up, then run the default graph (simulated world) for a bounded time
#   make test   set up, then run the test suite
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
DEMO_SECONDS ?= 60

.PHONY: setup demo test test-fast bench clean system-deps

setup: $(VENV)/.installed

# System packages: open3d needs libusb-1.0; iproute2 (ss, ip netns) and openssl for the multi-host tests.
system-deps:
	@if ! ldconfig -p | grep -q libusb-1.0.so.0 || ! command -v ss >/dev/null || ! command -v openssl >/dev/null; then \
	  echo "installing system packages (libusb-1.0-0, iproute2, openssl)"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq libusb-1.0-0 iproute2 openssl >/dev/null; \
	fi

$(VENV)/.installed: pyproject.toml | system-deps
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "Python >= 3.11 is needed, found " + sys.version' 
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@touch $@

demo: setup
	$(VENV)/bin/laundry demo --duration $(DEMO_SECONDS)

test: setup
	$(PY) -m pytest -q

# Unit tests only: no process started, no Zenoh session, no network namespace (about a minute).
test-fast: setup
	$(PY) -m pytest -q tests/unit

bench: setup
	$(VENV)/bin/laundry bench transport

clean:
	rm -rf $(VENV) runs build *.egg-info
