"""crowdtrack: online tracking of hundreds to thousands of people in dense crowd video.

The public import package. ``crowdtrack.io`` reads and writes the file formats of
SPEC section 4, ``crowdtrack.scenes`` generates crowd scenes with ground truth,
``crowdtrack.eval`` scores tracks against ground truth.
"""

from crowdtrack.errors import CrowdtrackError, InputError

__version__ = "0.1.0"

__all__ = ["CrowdtrackError", "InputError", "__version__"]
