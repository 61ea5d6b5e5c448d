"""The Fast DDS profile every process of the project starts its participant with.

Fast DDS 2.14 (Jazzy's) opens the shared-memory port of a participant it has just
discovered with a health check, and on a port nobody has written to yet that check sleeps
a third of the port's ``healthy_check_timeout_ms`` (1000 ms by default, so 333 ms) inside
the send path, while the other writers of the opening process wait for it
(eProsima/Fast-DDS#6535). So any participant that joins the domain on this computer (a
recorder, a ``ros2`` command, the other vehicle, a test's probe) stalled the publishers of
every process already running: 0.29-0.59 s gaps in the vehicle's ``tag/corners`` and the
sim's ``ground_truth/odom``, and a HOLD on "attitude data stale" (``t_stale_s`` 0.3 s) or
"no control step" in 7 of 15 flights that three processes joined during POSITIONING or
CONTACT; a ``publish()`` to a transient-local topic blocked 330 ms at about half the joins
of a default-configured reader.

The timing is stored in the port by the participant that creates it, the one that joins,
so the fix has to be in every newcomer: ``fastdds.xml`` (and ``onboard_fastdds.xml``, which
adds ``onboard``'s own setting) declares Fast DDS's built-in transports, shared memory then
UDPv4, with ``healthy_check_timeout_ms`` 150: a check then waits at most 50 ms. A process
that joins without this profile (a ``ros2`` command run with Fast DDS's defaults) still
costs the others a third of a second; docs/deploy.md tells the operator how to run tools.

Not under ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (or OFF, or ``ROS_LOCALHOST_ONLY=1``):
there rmw_fastrtps adds its own shared-memory and UDPv4 transports to the profile's, and
two of each delivered every image twice and put 2.7 times the bytes on the radio (the
ground-link flight, measured). There the project's processes keep rmw's transports and
Fast DDS's 1000 ms check; ``onboard`` takes ``onboard_localhost_fastdds.xml`` (its
property, no transports).

:func:`prepare` points ``FASTRTPS_DEFAULT_PROFILES_FILE`` at one of the two files before the
process makes its first participant (Fast DDS reads the file once, then), unless the user
has a profile file of their own; ``UAM_DDS_PROFILE=0`` leaves Fast DDS's defaults.
"""

import os
import pathlib
from typing import Optional, Tuple

PROFILE_ENVS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
ENABLE_ENV = 'UAM_DDS_PROFILE'
PROJECT = pathlib.Path(__file__).with_name('fastdds.xml')
ONBOARD = pathlib.Path(__file__).with_name('onboard_fastdds.xml')
ONBOARD_LOCALHOST = pathlib.Path(__file__).with_name('onboard_localhost_fastdds.xml')
OURS = (PROJECT, ONBOARD, ONBOARD_LOCALHOST)
RANGE_ENV = 'ROS_AUTOMATIC_DISCOVERY_RANGE'


def users_profile() -> Optional[Tuple[str, str]]:
    """Return ``(variable, path)`` of a profile file the user set (not one of ours), or None."""
    for name in PROFILE_ENVS:
        value = os.environ.get(name, '')
        if value and not _is_ours(value):
            return name, value
    return None


def active() -> bool:
    """Return True when Fast DDS will read our transports (``prepare`` took)."""
    value = os.environ.get(PROFILE_ENVS[0], '')
    return _is_ours(value) and not _is_ours(value, (ONBOARD_LOCALHOST,))


def rmw_brings_transports() -> bool:
    """Return True where the profile's transports must stay out (rmw's are the ones).

    rmw_fastrtps adds its own shared-memory and UDPv4 transports to the profile's for
    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` LOCALHOST (and the deprecated ``ROS_LOCALHOST_ONLY=1``,
    which Jazzy maps to it): two of each delivered every image twice (measured). OFF adds
    none but discovers no other participant, so no join can stall anything: left alone too.
    """
    kind = os.environ.get(RANGE_ENV, '').strip().upper()
    return kind in ('LOCALHOST', 'OFF') or os.environ.get('ROS_LOCALHOST_ONLY', '') == '1'


def _is_ours(value: str, ours: Tuple[pathlib.Path, ...] = OURS) -> bool:
    if not value:
        return False
    try:
        path = pathlib.Path(value).resolve()
    except (OSError, RuntimeError):
        return False
    return any(path == p.resolve() for p in ours)


def prepare(profile: pathlib.Path = PROJECT, replace_ours: bool = False) -> str:
    """Point Fast DDS at ``profile`` unless the user set a profile file; return a log line.

    Call before the process makes its first participant. A profile of ours already set (a
    parent's, inherited) is kept unless ``replace_ours`` (``onboard`` needs its own file).

    Args:
        profile: ``PROJECT`` or ``ONBOARD``.
        replace_ours: replace one of our files that is already set.
    """
    theirs = users_profile()
    if theirs is not None:
        return (f"{theirs[0]}={theirs[1]} is the user's: Fast DDS's shared-memory health "
                'check is as it sets it')
    if os.environ.get(ENABLE_ENV, '1').strip().lower() in ('0', 'false', 'off', 'no'):
        return f"{ENABLE_ENV}=0: Fast DDS's default transports"
    if rmw_brings_transports():
        if profile == ONBOARD:
            profile, replace_ours = ONBOARD_LOCALHOST, True
        else:
            if _is_ours(os.environ.get(PROFILE_ENVS[0], '')):
                os.environ.pop(PROFILE_ENVS[0])     # a parent's: not under LOCALHOST
            return (f"{RANGE_ENV}={os.environ.get(RANGE_ENV, '') or 'LOCALHOST'}: "
                    "rmw_fastrtps's own transports (Fast DDS's shared-memory check, "
                    '1000 ms)')
    current = os.environ.get(PROFILE_ENVS[0], '')
    if current and not replace_ours:
        return f'{PROFILE_ENVS[0]}={current}'
    if not profile.is_file():
        return f"{profile} missing (a broken install?): Fast DDS's default transports"
    os.environ[PROFILE_ENVS[0]] = str(profile)
    os.environ.pop(PROFILE_ENVS[1], None)       # ours, if it was there: one file, this one
    return f'{PROFILE_ENVS[0]}={profile}'
