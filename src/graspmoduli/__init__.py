"""graspmoduli: learning-augmented grasp transfer through Grasp Moduli Spaces.

Subpackages follow the data flow: ``objects`` → ``sensing`` → ``surfaces``. See the README and
``graspmoduli --help``.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
