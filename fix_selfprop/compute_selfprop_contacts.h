/* -*- c++ -*- ----------------------------------------------------------
   compute selfprop/contacts: elastic energy, dissipation rate, number and
   depth of the Hookean disk-disk and disk-wall contacts. Granular pair styles
   tally no potential energy, so the study's E = kinetic + elastic needs this.
------------------------------------------------------------------------- */

#ifndef LMP_COMPUTE_SELFPROP_CONTACTS_H
#define LMP_COMPUTE_SELFPROP_CONTACTS_H

#include "compute.h"

namespace LAMMPS_NS {

class ComputeSelfPropContacts : public Compute {
 public:
  ComputeSelfPropContacts(class LAMMPS *, int, char **);
  ~ComputeSelfPropContacts() override;

  void init() override;
  void setup() override;
  void init_list(int, class NeighList *) override;
  double compute_scalar() override;
  void compute_vector() override;

 private:
  // LAMMPS coefficients of the dashpot laws: F = kn*delta - meff*gamma*v
  double kn, gamman, gammat;
  int wall_flag;
  double wall_kn, wall_gamman, wall_gammat;
  double wall_lo[2], wall_hi[2];
  class NeighList *list;
  bigint computed_step;

  void tally();
};

}    // namespace LAMMPS_NS

#endif
