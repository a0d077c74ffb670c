"""Headless world: simulated e-puck2 robots, an acoustic source and the mission harness."""
