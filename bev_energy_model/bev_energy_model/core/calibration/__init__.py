"""Online calibration of a drive's road load and auxiliary draw from the measured pack power.

The backward model (``core.model``) predicts the battery terminal power from the speed, the grade
and the auxiliary power with one parameter set per preset.  Each real drive differs: tyres, road
surface, wind, load, a cold drivetrain, loads the log does not show.  :class:`LoadCalibrator`
learns those differences while driving from the measured terminal power ``V*I`` against the
model's own decomposition of it, and :class:`Calibration` turns them into a calibrated parameter
set (``Calibration.vehicle``) that the same chain runs with (so any consumer - the model node, the
range estimator, ``core.forecast`` - gets the calibrated prediction, streaming or vectorized).

Measurement (battery side)
--------------------------
Samples are grouped into windows of ``window_s`` of valid samples (10 s).  Per window the
innovation is the energy ``z = sum((P_meas - P_model) dt)`` [J] (``P_meas`` the trapezoid mean of
``V*I`` over the step, as ``core.tum.measured_energy_wh`` integrates), and the model's energy
sensitivity to each correction is the sum of the regressors::

    rolling       g * F_roll * v * dt        (F_roll = c_rr M g cos(theta), or EPA A)
    aero          g * F_aero * v * dt        (F_aero = 1/2 rho Cd A v^2, or EPA B v + C v^2)
    aux_w         dt                         (the aux draw is at the battery terminals; 0
                                              where a battery limit pins the terminal power)
    mass          g * (F_inertia + F_grade) * v * dt          (estimate_mass, the default)
    rolling_cold  g * F_roll * v * dt * exp(-d / cold_length_m)
    aux_start_w   dt * exp(-t / start_time_s)
    height_m      g_bar * M g   (minus the same on the previous window's height)

``g = dP_battery/dP_wheel`` is the chain's local gain (gearbox efficiency in the direction of the
flow times ``1 + dP_loss/dT / w`` of the motor loss map or efficiency map, by a central secant):
the regressors are taken at the battery with the model's loss derivative, so a correction of the
road load carries the drivetrain losses it causes.  Where the model clamps (regen limit with
friction brakes, motor or battery limits) and at standstill ``g = 0``: more road load there only
changes what the friction brakes take, so those samples say nothing about the road load (they
still inform the auxiliary states).  The measured terminal power holds no battery losses, so
none enter.  The alternative - regressing at the wheel (residual divided by ``g``, aux regressor
``1/g``) - measured as good on the fit trips (first vs second half of each trip: the same
stability; the same heavy-tailed residuals) and in simulation (``validate_forecast.py --part
design``); the battery form is kept because it also uses the samples where ``g = 0`` (standstill
and clamps: the aux draw) and never divides by a small gain.  The regressors are the model's own
sensitivity (tested against a finite difference of ``simulate``), and the linearisation is the
calibrated chain within 0.1 % of the energy for corrections of 30 % (tests).

States (a small parameter Kalman filter)
---------------------------------------
``rolling``, ``aero`` [factors on the preset's rolling force and C_d A], ``aux_w`` [W, the draw the
aux input does not show: base-load difference, an unlogged heater, a current-sensor offset x V],
``mass`` [factor on the inertia and grade forces], and two start-up transients the real trips
show: ``rolling_cold`` (a cold drivetrain and cold tyres: extra rolling force decaying over
``cold_length_m`` of distance; on the fit trips the logged motor torque puts the first 2 km at
+40-60 % (summer) and +110-175 % (winter) of the rolling force, ~+20 % after) and
``aux_start_w`` (the low-voltage system recharging after wake-up: at standstill the draw beyond
the logged HVAC and the base load is ~+190 W in the first 2 min, ~0 after 15-20 min).  Their
shapes are fitted by likelihood on the fit trips with the noise levels.  The
GPS-derived grade is wrong by metres of height over hundreds of metres of road: the height error
is a critically damped second-order Gauss-Markov process in distance (``height_m``,
``height_slope``; std ``height_std_m``, correlation length ``height_corr_length_m``) and the
window's energy holds ``M g g_bar (h_k - h_{k-1})`` (``height_prev_m`` keeps ``h_{k-1}``).  Its
states let a hill the log does not show be a hill, not a road-load change, and carry the grade
noise into the calibration's std.

Process model per window (distance ``S``, time ``T``): road-load factors are random walks in
*distance* (``road_q_per_km``), so a standstill, however long, neither moves them nor widens
their std; the aux offset is a random walk in *time* (``aux_q_w2_per_s``); the transient
amplitudes are constants.  Optional pulls towards the prior (``prior_length_km``,
``aux_prior_time_s``, off by default: on the fit trips they lower the likelihood and the
forecast's accuracy - they act as extra random walks - and the learned deviations do persist).
Each state starts at its prior (the preset: factor 1, 0 W) with a prior std and is clamped to
a physical range after each update, so constant speed (which cannot separate rolling from aero)
leaves the split at the prior's and standstill only moves the aux.

External charging (a charging stop inside a log, the CAN bridge running through it): a car at a
standstill only discharges, so a measured terminal power below ``-charging_power_w`` there is a
charger, not a load: the sample counts as no measurement (``Calibration.charging_samples``).
Taken as an unlogged draw, a 20-minute 40 kW charge pinned ``aux_w`` at ``aux_min_w`` and moved
the rolling factor by 0.1 (``tests/core/test_calibration.py``).

Noise and robustness: the window's measurement variance is ``s * (power_noise_w2s * T +
power_rel_w2s * int P_model^2 dt)``, where the scale ``s`` is estimated from the innovations
(clipped variance matching over ``adapt_windows`` windows, bounded): it settles at ~0.5-1 on the
simulated aged pack and at 2-9 on the real trips, so one configuration serves both.  A window
whose normalised innovation squared exceeds ``gate_nis`` is down-weighted to that bound (bounded
influence: one bad sample or a spike cannot drive a parameter off).  A run of one-signed
innovations (the sum of the last ``change_window`` normalised innovations, each clipped at the
gate, beyond ``change_threshold`` sqrt(N)) is a change - heater on, a trailer, or a hill the
GPS height does not show: from the most likely onset within those windows, the candidate whose
jump best explains the innovations since then (Bayes factor, each jump with a prior of
``change_max_prior_sd`` of the state's prior std) - one level state (rolling, aero, aux, mass) or
a slope error of the height states (``change_hill``: energy per distance, fading over the
height error's correlation length) - jumps by its posterior mean and its variance grows, and the
gate is off for the next windows - so the estimate follows within a few windows instead of
being smeared over the drive, and a hill is not carried to the end as a heavier car, more
rolling resistance or an unlogged heater (``validate_forecast.py --part sim``: a 30 m climb the
GPS does not show took the mass factor +0.32 before; the test places one at 10 points of a city
drive).  Non-finite inputs are skipped, absurd ones
counted; a non-finite update is discarded; outputs are never NaN.

The noise levels and transient shapes (``CalibrationConfig`` defaults) maximise the innovation
likelihood on the fit trips (``validate/validate_forecast.py --part noise``; the odd-numbered TUM
trips), the priors are physical spreads.

Why a Kalman filter and not RLS with forgetting: measured (``validate_forecast.py --part
design``): on the fit trips the filter's forecast error is 6.5 % median / 11.6 % mean against
9.3-10.1 % / 18.5-20 % for RLS with 300 s - 2 h forgetting on the same windows, and in simulation
RLS ends 9-18 % off in the rolling factor where the filter is within 2 %.  Exponential forgetting
forgets per window whether or not the window carried information about a parameter (its
covariance winds up at standstill and at constant speed), has no place for the height error or
the transients, and its covariance is not a std without a separate noise estimate; the filter's
forgetting is process noise per kilometre or per second on the state it belongs to.

``LoadCalibrator.step`` is the streaming path (one model row and one measurement per sample);
:func:`run_calibration` the whole-array path over a ``SimResult``; both close the same windows and
share the same update, so they give the same numbers (to float summation order, 1e-9).
"""

from .chain import BATTERY_LIMIT_BITS, CLAMP_BITS, ChainGain, calibrated_vehicle
from .config import CALIBRATION_NAMES, CalibrationConfig
from .estimator import CalibrationRun, LoadCalibrator, run_calibration
from .online import OnlineCalibration, WindowResult
from .reference import ReferenceConsumption, reference_consumption_model
from .snapshot import Calibration

__all__ = [
    'CalibrationConfig',
    'Calibration',
    'LoadCalibrator',
    'ChainGain',
    'CalibrationRun',
    'run_calibration',
    'calibrated_vehicle',
    'ReferenceConsumption',
    'OnlineCalibration',
    'WindowResult',
    'reference_consumption_model',
    'CALIBRATION_NAMES',
    'CLAMP_BITS',
    'BATTERY_LIMIT_BITS',
]
