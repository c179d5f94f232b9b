# One entry point: `make demo` runs the main job, `make test` runs the test suite. Both create .venv when missing.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv demo test bench clean

venv: $(STAMP)

$(STAMP): requirements.txt requirements-interfaces.txt setup.py scripts/build_interfaces.sh
	@if ! ldconfig -p | grep -q libusb-1.0.so.0; then \
		echo "installing libusb-1.0-0 (needed by open3d)"; \
		(apt-get update -qq && apt-get install -y -qq libusb-1.0-0) >/dev/null || \
		{ echo "could not install libusb-1.0-0: run 'apt-get install libusb-1.0-0' as root"; exit 1; }; \
	fi
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	scripts/build_interfaces.sh $(VENV)
	@touch $(STAMP)

demo: venv
	$(VENV)/bin/ptt demo

test: venv
	$(PY) -m pytest -q

bench: venv
	$(PY) bench/attention_scaling.py

clean:
	rm -rf build install log .pytest_cache
