"""afmfit: AFM force curves of soft solids with a spherical tip, with the solid's surface tension.

SI units everywhere inside the package (m, N, Pa, N/m).
"""

__version__ = "0.1.0"
