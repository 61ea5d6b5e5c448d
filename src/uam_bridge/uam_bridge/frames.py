"""ENU/FLU <-> NED/FRD conversions: they live in ``uam_common.fcu.frames`` (shared core)."""

from uam_common.fcu.frames import (D_FLU_FRD, enu_to_ned, flu_to_frd, FrameError,  # noqa: F401
                                   frd_to_flu, ned_to_enu, Quat, quat_enu_flu_to_ned_frd,
                                   quat_ned_frd_to_enu_flu, T_NED_ENU, Vec3)
