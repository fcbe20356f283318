"""The pybullet work cell: scene, rules of cloth handling, meshes and looks."""
