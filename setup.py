"""Build the compiled kernels (Cython).  Metadata lives in pyproject.toml.

Every extension is compiled with the same flags; the kernels are pure C
(`noexcept nogil`), so no numpy headers are needed.
"""
from Cython.Build import cythonize
from setuptools import Extension, setup

EXTENSIONS = [
    "ilc_core.fixed._fixed",
    "ilc_core.fixed._fixed_kernels",
    "ilc_core.laws._ilc",
    "clutch_model._nominal",
    "ilc_core.laws._norm_optimal",
    "ilc_core.observer._observer",
    "clutch_model._physics",
    "firmware_sim._plant",
]

ext_modules = [
    Extension(
        name,
        [name.replace(".", "/") + ".pyx"],
        extra_compile_args=["-O3"],
        libraries=["m"],
    )
    for name in EXTENSIONS
]

setup(
    ext_modules=cythonize(
        ext_modules,
        language_level=3,
        compiler_directives={
            "boundscheck": False,
            "wraparound": False,
            "cdivision": True,
            "initializedcheck": False,
        },
    )
)
