/*
 * ccik_real.h -- the one definition of ccik_real for every ccik C source of a folder.
 *
 * ccik_real is CCIK_REAL; compile with -DCCIK_REAL=float (or double) to choose it for the whole
 * build. `ccik codegen` writes this file into each generated folder with that folder's default
 * (double, or float for `--float`), and ccik.h, ccik_qp.h, ccik_rr.h and ccik_controller.h all
 * take ccik_real from here, so a folder compiled without its Makefile cannot mix precisions.
 */
#ifndef CCIK_REAL_H
#define CCIK_REAL_H

#ifndef CCIK_REAL
#define CCIK_REAL double
#endif
typedef CCIK_REAL ccik_real;

#endif /* CCIK_REAL_H */
