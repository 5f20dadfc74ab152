"""Zero-phase low-pass of a retargeted clip: ``limbctl track --lowpass HZ`` and ``limbctl serve --bvh``.

Marker noise, small in the angles, is what the reference's fed-forward acceleration amplifies most:
white noise of standard deviation ``s`` [rad] at frame rate ``fs`` [1/s] has second differences of
standard deviation ``sqrt(6) s fs^2`` (0.5 deg at 120 fps: 300 rad/s^2), beyond what the muscles give,
so an unfiltered 120 fps clip saturates. Gait kinematics are low-passed at about 6 Hz before they
are differentiated, by a second-order Butterworth filter run forward and then backward over the record,
which cancels its phase lag (Winter 2009, *Biomechanics and Motor Control of Human Movement*, 4th ed.,
Wiley: the filter, and 6 Hz for the markers of walking from residual analysis). :func:`lowpass` does that.

What is filtered: the retargeted hinge angles (:attr:`~limbctl.reference.retarget.Retargeted.angles`),
the reference the muscles track, before it is sampled. They are scalar angles, continuous over time and
never wrapped (each hinge's angle lies in its range, at most 240 deg wide, ``retarget`` wraps it nearest
the range's centre), so they are filtered as they stand; the BVH's Euler channels are not (a channel
can jump between the two Euler solutions of one rotation, which a filter would smear into poses the
clip never had), and neither are quaternions, whose components filtered apart leave the unit sphere.
The retarget residual, clipped fraction and jumps are reported of the clip's own angles
(``limbctl track`` keeps the unfiltered :class:`~limbctl.reference.retarget.Retargeted` and samples the
filtered one). With ``--root follow`` the pelvis' own trajectory is not filtered.

The order, stated: **second-order Butterworth, applied twice** (forward and backward,
``scipy.signal.sosfiltfilt``): fourth order in attenuation, zero phase. Each pass attenuates, so the
single pass' cutoff is set above the requested one such that the two passes together are at -3 dB
at ``cutoff_hz`` (Robertson & Dowling 2003, J. Electromyogr. Kinesiol. 13:569, the double-pass
correction ``C = (2^(1/2) - 1)^(1/4) = 0.802``): for the bilinear-transform Butterworth the two passes'
gain is ``1 / (1 + (tan(pi f / fs) / tan(pi f1 / fs))^4)``, so ``tan(pi f1 / fs) = tan(pi fc / fs) / C``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from limbctl.errors import LimbctlError

LOWPASS_HZ = 6.0
"""Default cutoff [Hz] (-3 dB of the two passes): the gait convention (Winter 2009)."""

ORDER = 2
"""Order of each of the two passes [-] (fourth order in attenuation over both, zero phase)."""

DOUBLE_PASS_C = (2.0 ** 0.5 - 1.0) ** (1.0 / (2 * ORDER))
"""Robertson & Dowling's (2003) correction of a Butterworth's cutoff for two passes [-] (0.802)."""

DESIGN = "Butterworth, 2nd order, forward and backward (zero phase, 4th order in attenuation)"
"""What ``summary.json`` says of the filter."""


def single_pass_cutoff(cutoff_hz: float, fs: float) -> float:
    """Cutoff [Hz] of each pass such that both together are at -3 dB at ``cutoff_hz`` [Hz] (``fs`` [1/s])."""
    return fs / math.pi * math.atan(math.tan(math.pi * cutoff_hz / fs) / DOUBLE_PASS_C)


def check_cutoff(cutoff_hz: float, frame_time: float, source: str) -> None:
    """Refuse a cutoff [Hz] that is negative or not below the clip's Nyquist frequency (one line; within 1e-6 of
    it counts as at it: files round the frame time, 30 fps to 0.03333333 s, a Nyquist of 15.0000002 Hz)."""
    nyquist = 0.5 / frame_time
    if not (math.isfinite(cutoff_hz) and (cutoff_hz == 0 or 0 < cutoff_hz < nyquist * (1 - 1e-6))):
        raise LimbctlError(f"--lowpass must be 0 (off) or within (0, {nyquist:g}) Hz, below the Nyquist frequency "
                           f"of {source} ({1 / frame_time:g} frames per second), got {cutoff_hz:g}")


def lowpass_angles(q: np.ndarray, frame_time: float, cutoff_hz: float) -> np.ndarray:
    """``q`` ``(F, n)`` [rad] sampled every ``frame_time`` [s], low-passed along frames at ``cutoff_hz`` [Hz]
    (-3 dB; see the module docstring), zero phase. Each end is padded by its odd reflection (``2 q_0 - q_k``:
    the value and rate carry on) over three periods of the cutoff (the filter's response has died out by
    then; scipy's default of 9 frames leaves a transient of 1 % of a 2 Hz sine's amplitude at 120 fps),
    or the whole clip if shorter."""
    from scipy.signal import butter, sosfiltfilt

    fs = 1.0 / frame_time
    sos = butter(ORDER, single_pass_cutoff(cutoff_hz, fs), output="sos", fs=fs)
    return sosfiltfilt(sos, q, axis=0, padlen=min(math.ceil(3 * fs / cutoff_hz), q.shape[0] - 1))


def lowpass(ret, cutoff_hz: float):
    """``ret`` (:class:`~limbctl.reference.retarget.Retargeted`) with its hinge angles low-passed at
    ``cutoff_hz`` [Hz] (0: ``ret`` itself) and clipped to the ranges again (the filter rounds off a clip's
    stay at a range's end, overshooting it by a little)."""
    check_cutoff(cutoff_hz, ret.frame_time, ret.source)
    if cutoff_hz == 0:
        return ret
    q = np.clip(lowpass_angles(ret.angles, ret.frame_time, cutoff_hz), ret.ranges[:, 0], ret.ranges[:, 1])
    q.flags.writeable = False
    return replace(ret, angles=q, _splines={})


def describe(cutoff_hz: float, frame_time: float) -> dict:
    """``summary.json``'s record of the filter."""
    if cutoff_hz == 0:
        return {"cutoff_hz": 0.0, "design": "off"}
    return {"cutoff_hz": cutoff_hz, "design": DESIGN,
            "single_pass_cutoff_hz": single_pass_cutoff(cutoff_hz, 1.0 / frame_time)}
