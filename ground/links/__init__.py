"""The ground station's links to the robots: ``ugv`` (serial, the agc protocol) and
``uav`` (attitude out, attitude and position back), each a small interface with a
real and a simulated backend, in the manner of python-can's buses."""
