"""The paper's model: geometry, kinematics, statics, dynamics, sections 5-6, fast single-pose kernels."""
