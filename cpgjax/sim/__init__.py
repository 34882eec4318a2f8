"""The NEST-exact LIF engine: neurons, networks, inputs, the delivery plan, the simulator, NEST interchange."""
