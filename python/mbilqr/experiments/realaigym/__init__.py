"""The RealAIGym double-pendulum arena: the benchmark's simulation, its three protocols, the
report, and the recipe that grows one global memory per robot (docs/realaigym.md)."""
