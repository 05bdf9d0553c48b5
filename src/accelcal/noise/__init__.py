r"""Allan deviation of a still recording and the IEEE Std 952 noise readings.

The overlapping Allan variance of samples :math:`y_i` (any units, rate :math:`f_s`,
:math:`\tau_0 = 1/f_s`) at cluster time :math:`\tau = m \tau_0` is computed from the
integrated signal ("phase") :math:`x_0 = 0,\ x_{j} = \tau_0 \sum_{i<j} (y_i - \bar y)`,
:math:`j = 0 \dots n`:

.. math::

    \sigma^2(\tau) = \frac{1}{2 \tau^2 (n + 1 - 2m)}
        \sum_{j=0}^{n - 2m} \left(x_{j+2m} - 2 x_{j+m} + x_j\right)^2 ,

([SP1065]_ Eq. (11); removing the mean changes nothing but the rounding). A still
accelerometer's curve is read with the standard power-law model ([IEEE952]_ Annex C, Table C.1;
[ElSheimy2008]_ Table 1):

.. math::

    \sigma^2(\tau) = \frac{N^2}{\tau} + \frac{2 \ln 2}{\pi} B^2 + \frac{K^2 \tau}{3},

with :math:`N` the velocity random walk (white noise, slope -1/2, read at :math:`\tau = 1`
s), :math:`B` the bias instability (flicker noise, flat region at :math:`0.664\,B`) and
:math:`K` the rate random walk (slope +1/2, read at :math:`\tau = 3` s).

Units. With samples in `u` (g, m/s^2, counts), :math:`N` is in u/sqrt(Hz) = u sqrt(s), the
level of the *two-sided* power spectral density of IEEE 952, so the per-sample standard
deviation of white noise at rate :math:`f_s` is :math:`\sigma = N \sqrt{f_s}` (Kalibr's
"continuous-time noise density" follows the same convention). A datasheet that quotes a
one-sided density over :math:`0 \dots f_s/2` gives :math:`\sqrt 2\, N`. :math:`B` is in u,
:math:`K` in u/s/sqrt(Hz) = u/sqrt(s).

References
----------
.. [IEEE952] IEEE Std 952-1997, *IEEE Standard Specification Format Guide and Test Procedure
   for Single-Axis Interferometric Fiber Optic Gyros*, Annex C (Allan variance method).
.. [ElSheimy2008] N. El-Sheimy, H. Hou and X. Niu, "Analysis and modeling of inertial sensors
   using Allan variance", *IEEE Trans. Instrum. Meas.* 57(1), 140-149, 2008.
.. [SP1065] W. J. Riley, *Handbook of Frequency Stability Analysis*, NIST Special
   Publication 1065, 2008 (Eq. (11); EDF in Table 5, Sec. 5.3).
.. [HAB1981] D. A. Howe, D. W. Allan and J. A. Barnes, "Properties of signal sources and
   measurement methods", *Proc. 35th Annual Frequency Control Symposium*, 1981.

Layout: `_validate` (the front doors' checks) and `_results` (the frozen results) at the
bottom; `_allan` (the curve and its kernel), `_readings` (N, B, K from it), `_simulate`
(noise of known N, B, K) and `_still` (is the recording one still stretch) above them.
This module only gathers their public names.
"""

from __future__ import annotations

from ._allan import TauSpec, allan
from ._readings import BIAS_INSTABILITY_FACTOR, characterise, noise_readings
from ._results import AllanDeviation, AxisNoise, NoiseReport, Reading
from ._simulate import simulate_noise, simulate_rest
from ._still import check_still

__all__ = [
    "BIAS_INSTABILITY_FACTOR",
    "AllanDeviation",
    "AxisNoise",
    "NoiseReport",
    "Reading",
    "TauSpec",
    "allan",
    "characterise",
    "check_still",
    "noise_readings",
    "simulate_noise",
    "simulate_rest",
]
