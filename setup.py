"""Build of the optional compiled kernels (``liveteach.models._kernels``); everything else is in
pyproject.toml. Without a C compiler the build goes on and the numpy path is used."""
import sys

from setuptools import Extension, setup

# (-fno-fast-math last: the kernels need IEEE arithmetic whatever CFLAGS say)
args = [] if sys.platform == "win32" else ["-O3", "-Wno-psabi", "-fno-fast-math"]
setup(ext_modules=[Extension("liveteach.models._kernels", ["src/liveteach/models/_kernels.c"],
                             extra_compile_args=args, depends=["src/liveteach/models/_kernels_impl.h"],
                             optional=True)])
