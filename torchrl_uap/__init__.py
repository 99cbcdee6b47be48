"""torchrl-uap: universal adversarial perturbations against behaviour-cloning robot policies.

Importing the package first fixes the process-level order that MuJoCo's software renderer needs
(see :mod:`torchrl_uap._bootstrap`), so ``import torchrl_uap`` is safe before or after any other
import as long as it comes before the first render.
"""

from torchrl_uap import _bootstrap  # noqa: F401  (must stay first)

__version__ = "0.1.0"

__all__ = ["__version__"]
