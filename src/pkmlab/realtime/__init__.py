"""Running pkmlab's controllers against a clock and a robot: the hardware interface, the
fixed-rate control loop with execution-time statistics, and the virtual target over UDP."""
