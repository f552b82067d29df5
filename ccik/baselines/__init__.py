"""Plain-numpy reference implementations used as benchmark baselines ("what a researcher
typically writes"), independent of the CasADi models."""
