"""Software-in-the-loop simulator: bridge world, quadrotor physics, sensors, and an
autopilot that speaks MAVLink 2 like ArduCopter."""
