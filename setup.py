"""Package discovery for setuptools (everything else is in pyproject.toml).

kernels/, envs/ and train_reliability/ are top-level folders of the repository but install
inside the rtnav namespace as rtnav.kernels, rtnav.envs and rtnav.train_reliability, so nothing
named `envs` lands in site-packages. Every folder with an __init__.py under the four roots is
a package; none is listed by hand.
"""

from setuptools import find_packages, setup

ROOTS = {
    "rtnav": "rtnav",
    "rtnav.kernels": "kernels",
    "rtnav.envs": "envs",
    "rtnav.train_reliability": "train_reliability",
}


def packages() -> list[str]:
    found = []
    for name, folder in ROOTS.items():
        found.append(name)
        found += [f"{name}.{sub}" for sub in find_packages(folder)]
    return sorted(set(found))


setup(package_dir=ROOTS, packages=packages())
