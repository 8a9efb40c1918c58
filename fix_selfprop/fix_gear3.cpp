/* ----------------------------------------------------------------------
   fix ID group gear3

   Predictor (Taylor expansion of the four values):
     x += dt v + dt^2/2 a + dt^3/6 b;  v += dt a + dt^2/2 b;  a += dt b
   Corrector, with da = F(x_p, v_p)/m - a_p:
     x += c0 dt^2/2 da;  v += c1 dt/2 da;  a += c2 da;  b += 3 c3 da / dt
   with Gear's coefficients for second-order equations, four values:
   c0 = 1/6, c1 = 5/6, c2 = 1, c3 = 1/3 (Allen & Tildesley, App. E).

   The derivatives travel with atoms across ranks and are kept in restart
   files, so a continued run picks up where it stopped. They are initialised
   (a = F/m, b = 0) the first time an atom is integrated: at that point
   atom->f holds the force of the setup pass after every fix has added its
   share (fix setup() runs in definition order, so a drive or wall fix
   defined after this one would be missing from f inside our own setup()).

   Velocity-dependent forces (dashpots, drive) are evaluated with the
   predicted velocity, which keeps the method third order for them, but these
   coefficients make the corrector unstable on a drag v' = -lambda v beyond
   lambda*dt ~ 0.54 (velocity-Verlet: 2); see GEAR3_MAX_DAMPING_STEP in selfprop/scene.py.
------------------------------------------------------------------------- */

#include "fix_gear3.h"

#include "atom.h"
#include "error.h"
#include "force.h"
#include "memory.h"
#include "update.h"

using namespace LAMMPS_NS;
using namespace FixConst;

static constexpr int NHIST = 7;
static constexpr double C0 = 1.0 / 6.0;
static constexpr double C1 = 5.0 / 6.0;
static constexpr double C2 = 1.0;
static constexpr double C3 = 1.0 / 3.0;

FixGear3::FixGear3(LAMMPS *lmp, int narg, char **arg) : Fix(lmp, narg, arg), dt(0.0), hist(nullptr)
{
  if (narg != 3) error->all(FLERR, "Fix gear3 takes no arguments (got {})", narg - 3);
  time_integrate = 1;
  restart_peratom = 1;
  // atoms created after this fix (create_atoms, deposit) start without history
  create_attribute = 1;

  FixGear3::grow_arrays(atom->nmax);
  atom->add_callback(Atom::GROW);
  atom->add_callback(Atom::RESTART);
  for (int i = 0; i < atom->nmax; i++)
    for (int k = 0; k < NHIST; k++) hist[i][k] = 0.0;
}

FixGear3::~FixGear3()
{
  if (copymode) return;
  atom->delete_callback(id, Atom::GROW);
  atom->delete_callback(id, Atom::RESTART);
  memory->destroy(hist);
}

int FixGear3::setmask()
{
  int mask = 0;
  mask |= INITIAL_INTEGRATE;
  mask |= FINAL_INTEGRATE;
  return mask;
}

void FixGear3::init()
{
  dt = update->dt;
  if (!atom->rmass_flag && !atom->mass_setflag) error->all(FLERR, "Fix gear3 needs masses");
}

void FixGear3::reset_dt()
{
  dt = update->dt;
}

void FixGear3::initial_integrate(int /*vflag*/)
{
  double **x = atom->x;
  double **v = atom->v;
  double **f = atom->f;
  const double *rmass = atom->rmass;
  const double *mass = atom->mass;
  const int *type = atom->type;
  const int *mask = atom->mask;
  const double dt2 = 0.5 * dt * dt;
  const double dt3 = dt * dt * dt / 6.0;
  for (int i = 0; i < atom->nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    double *h = hist[i];
    if (h[6] == 0.0) {
      const double minv = 1.0 / (rmass ? rmass[i] : mass[type[i]]);
      for (int d = 0; d < 3; d++) {
        h[d] = f[i][d] * minv;
        h[3 + d] = 0.0;
      }
      h[6] = 1.0;
    }
    for (int d = 0; d < 3; d++) {
      x[i][d] += dt * v[i][d] + dt2 * h[d] + dt3 * h[3 + d];
      v[i][d] += dt * h[d] + dt2 * h[3 + d];
      h[d] += dt * h[3 + d];
    }
  }
}

void FixGear3::final_integrate()
{
  double **x = atom->x;
  double **v = atom->v;
  double **f = atom->f;
  const double *rmass = atom->rmass;
  const double *mass = atom->mass;
  const int *type = atom->type;
  const int *mask = atom->mask;
  const double dt2 = 0.5 * dt * dt;
  const double dthalf = 0.5 * dt;
  const double c3dt = 3.0 * C3 / dt;
  for (int i = 0; i < atom->nlocal; i++) {
    if (!(mask[i] & groupbit)) continue;
    const double minv = 1.0 / (rmass ? rmass[i] : mass[type[i]]);
    double *h = hist[i];
    for (int d = 0; d < 3; d++) {
      const double da = f[i][d] * minv - h[d];
      x[i][d] += C0 * dt2 * da;
      v[i][d] += C1 * dthalf * da;
      h[d] += C2 * da;
      h[3 + d] += c3dt * da;
    }
  }
}

double FixGear3::memory_usage()
{
  return static_cast<double>(atom->nmax) * NHIST * sizeof(double);
}

void FixGear3::grow_arrays(int nmax)
{
  memory->grow(hist, nmax, NHIST, "gear3:hist");
}

void FixGear3::set_arrays(int i)
{
  for (int k = 0; k < NHIST; k++) hist[i][k] = 0.0;
}

void FixGear3::copy_arrays(int i, int j, int /*delflag*/)
{
  for (int k = 0; k < NHIST; k++) hist[j][k] = hist[i][k];
}

int FixGear3::pack_exchange(int i, double *buf)
{
  for (int k = 0; k < NHIST; k++) buf[k] = hist[i][k];
  return NHIST;
}

int FixGear3::unpack_exchange(int nlocal, double *buf)
{
  for (int k = 0; k < NHIST; k++) hist[nlocal][k] = buf[k];
  return NHIST;
}

int FixGear3::pack_restart(int i, double *buf)
{
  // first value is the count of values including itself, as LAMMPS expects
  buf[0] = NHIST + 1;
  for (int k = 0; k < NHIST; k++) buf[k + 1] = hist[i][k];
  return NHIST + 1;
}

void FixGear3::unpack_restart(int nlocal, int nth)
{
  double **extra = atom->extra;
  int m = 0;
  for (int i = 0; i < nth; i++) m += static_cast<int>(extra[nlocal][m]);
  m++;
  for (int k = 0; k < NHIST; k++) hist[nlocal][k] = extra[nlocal][m++];
}

int FixGear3::size_restart(int /*nlocal*/)
{
  return NHIST + 1;
}

int FixGear3::maxsize_restart()
{
  return NHIST + 1;
}
