"""canon: learned non-rigid shape matching by canonical embeddings."""
from setuptools import find_packages, setup

setup(
    name="canon",
    version="0.1.0",
    description="Learning Canonical Embedding for Non-rigid Shape Matching (Sharma & Ovsjanikov)",
    long_description=open("README.md", encoding="utf-8").read(),
    long_description_content_type="text/markdown",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(include=["canon", "canon.*", "geodesics", "geodesics.*",
                                    "data_tools", "data_tools.*"]),
    # the shipped models: weights and card, 0.9-3.8 MB each (canon/models; python -m canon models)
    package_data={"canon": ["configs/*.yaml", "models/*.pt", "models/*.json", "models/*.md",
                              "models/frames/*.pt"]},
    install_requires=[
        "torch>=2.1,<2.15",
        "numpy>=1.24",
        "scipy>=1.10",
        "numba>=0.58",
        "libigl>=2.5",
        "pymeshlab>=2023.12",
        "potpourri3d>=1.0",
        # point-cloud Laplace-Beltrami basis (ZoomOut on point clouds; data_tools.spectral)
        "robust-laplacian>=1.0",
        "tqdm>=4.60",
        "matplotlib>=3.7",
        "pyyaml>=6.0",
        "anny==0.6.2",
    ],
    extras_require={
        "test": ["pytest>=7", "pytest-benchmark>=4"],
    },
)
