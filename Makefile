# Two commands on a fresh Debian/Ubuntu machine with Python >= 3.11:
#   make demo   set up, then run the default graph (simulated world) for a bounded time
#   make test   set up, then run the test suite
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
DEMO_SECONDS ?= 60

.PHONY: setup demo test test-fast bench clean system-deps hems-model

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

# The packaged pair-scorer model of the hems operator (method learned): 120 placed towels on the
# simulated table (hand towel seeds 52000 and 52100, bath towel 53000; 40 each), then training.
HEMS_SCENES := runs/hems-model
hems-model: setup
	$(VENV)/bin/laundry sim generate --scene table --placement placed --cloth hand_towel --camera xtion --grid 14 22 --count 40 --seed 52000 --jobs 2 --out $(HEMS_SCENES)/hand_towel_52000
	$(VENV)/bin/laundry sim generate --scene table --placement placed --cloth hand_towel --camera xtion --grid 14 22 --count 40 --seed 52100 --jobs 2 --out $(HEMS_SCENES)/hand_towel_52100
	$(VENV)/bin/laundry sim generate --scene table --placement placed --cloth bath_towel --camera xtion --grid 14 22 --count 40 --seed 53000 --jobs 2 --out $(HEMS_SCENES)/bath_towel_53000
	$(VENV)/bin/laundry hems train-scorer --data $(HEMS_SCENES)/hand_towel_52000 $(HEMS_SCENES)/hand_towel_52100 $(HEMS_SCENES)/bath_towel_53000 -o operators/hems/models/pair_scorer.npz

clean:
	rm -rf $(VENV) runs build *.egg-info
