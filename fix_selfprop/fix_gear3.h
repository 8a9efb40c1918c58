/* -*- c++ -*- ----------------------------------------------------------
   fix gear3: third-order Gear predictor-corrector (four values: x, v, and
   the second and third time derivatives of x), the integrator of the 1995
   study. Forces, velocity-dependent ones included, are evaluated at the
   predicted positions and velocities.
------------------------------------------------------------------------- */

#ifndef LMP_FIX_GEAR3_H
#define LMP_FIX_GEAR3_H

#include "fix.h"

namespace LAMMPS_NS {

class FixGear3 : public Fix {
 public:
  FixGear3(class LAMMPS *, int, char **);
  ~FixGear3() override;

  int setmask() override;
  void init() override;
  void initial_integrate(int) override;
  void final_integrate() override;
  void reset_dt() override;

  double memory_usage() override;
  void grow_arrays(int) override;
  void copy_arrays(int, int, int) override;
  void set_arrays(int) override;
  int pack_exchange(int, double *) override;
  int unpack_exchange(int, double *) override;
  int pack_restart(int, double *) override;
  void unpack_restart(int, int) override;
  int size_restart(int) override;
  int maxsize_restart() override;

 private:
  double dt;
  // per atom: [0..2] second derivative of x, [3..5] third derivative, [6] 1 once initialised
  double **hist;
};

}    // namespace LAMMPS_NS

#endif
