# rosdep keys that tethered_ukf needs and ros/rosdistro (rosdep/python.yaml) does not define.
# Add this file as a rosdep source once per machine, then `rosdep update`:
#   echo "yaml file://$PWD/rosdep/tethered_ukf.yaml" | \
#     sudo tee /etc/ros/rosdep/sources.list.d/50-tethered-ukf.list
# Each key follows rosdistro's naming (python3-<name>-pip for a package only pip provides),
# so that it can be proposed upstream unchanged and this file dropped.
python3-pygeomag-pip:
  debian:
    pip:
      packages: [pygeomag]
  fedora:
    pip:
      packages: [pygeomag]
  osx:
    pip:
      packages: [pygeomag]
  ubuntu:
    pip:
      packages: [pygeomag]
python3-threadpoolctl-pip:
  debian:
    pip:
      packages: [threadpoolctl]
  fedora:
    pip:
      packages: [threadpoolctl]
  osx:
    pip:
      packages: [threadpoolctl]
  ubuntu:
    pip:
      packages: [threadpoolctl]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  fedora:
    pip:
      packages: [mcap]
  osx:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-filterpy-pip:             # test_depend: the benchmark's comparison (optional)
  debian:
    pip:
      packages: [filterpy]
  fedora:
    pip:
      packages: [filterpy]
  osx:
    pip:
      packages: [filterpy]
  ubuntu:
    pip:
      packages: [filterpy]
python3-numba-pip:               # test_depend: the compiled SR-UKF step (optional)
  debian:
    pip:
      packages: [numba]
  fedora:
    pip:
      packages: [numba]
  osx:
    pip:
      packages: [numba]
  ubuntu:
    pip:
      packages: [numba]
