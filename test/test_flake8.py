# Copyright 2017 Open Source Robotics Foundation, Inc.
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

import json
import subprocess
import sys

import pytest

_FLAKE8 = ('import json; from ament_flake8.main import main_with_errors; '
           'rc, errors = main_with_errors(argv=[]); print(json.dumps([rc, errors]))')


@pytest.mark.flake8
@pytest.mark.linter
@pytest.mark.slow
def test_flake8():
    # In a fresh process: flake8 forks its checkers, and a fork of a test process where
    # rclpy and Fast DDS have run can crash in the child and hang the pool.
    done = subprocess.run([sys.executable, '-c', _FLAKE8], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    rc, errors = json.loads(done.stdout.strip().splitlines()[-1])
    assert rc == 0, \
        'Found %d code style errors / warnings:\n' % len(errors) + \
        '\n'.join(errors)
