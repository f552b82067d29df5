/* ccik calibration: the measurement function over N samples, appended to the CasADi-generated
 * source of the two measurement functions (ccik/calibrate/measurement_model.py), which defines
 * before it the sizes and names below:
 *   CAL_ARG, CAL_RES, CAL_IW, CAL_W  the functions' argument, result and work sizes (the larger);
 *   CAL_NU, CAL_P                    inputs per sample, parameters;
 *   CAL_FJ, CAL_FY                   the functions with and without the Jacobian.
 * inputs (N, NU) row-major, y (N, 3), dy_dtheta (N, P, 3): per sample the 3 x P Jacobian
 * column-major; jacobian NULL: positions only. */
void ccik_calibration_batch(long n, const casadi_real *inputs, const casadi_real *theta,
                            const casadi_real *rotation_guess, casadi_real *y, casadi_real *jacobian)
{
  const casadi_real *arg[CAL_ARG];
  casadi_real *res[CAL_RES];
  casadi_int iw[CAL_IW + 1];
  casadi_real w[CAL_W + 1];
  long k;
  arg[1] = theta;
  arg[2] = rotation_guess;
  for (k = 0; k < n; ++k) {
    arg[0] = inputs + k * CAL_NU;
    res[0] = y + 3 * k;
    if (jacobian) {
      res[1] = jacobian + 3 * CAL_P * k;
      CAL_FJ(arg, res, iw, w, 0);
    } else {
      CAL_FY(arg, res, iw, w, 0);
    }
  }
}
