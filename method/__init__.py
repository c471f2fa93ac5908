"""D-Prism, the reference method: superquadric primitives with bound Gaussians, moved by a
deformation network, trained from one monocular video (PyTorch, CPU first)."""
