/* ----------------------------------------------------------------------
   Registers the fixes selfprop, selfprop/walls and gear3 and the compute
   selfprop/contacts as a LAMMPS plugin.
   The wheel ships no lammpsplugin.h, so the (stable, C) plugin ABI is
   declared here; the version string is taken from the running instance.
------------------------------------------------------------------------- */

#include "compute_selfprop_contacts.h"
#include "fix_selfprop.h"
#include "fix_selfprop_walls.h"
#include "fix_gear3.h"

#include "lammps.h"

using namespace LAMMPS_NS;

extern "C" {
typedef void *(lammpsplugin_factory1)(void *);
typedef void *(lammpsplugin_factory2)(void *, int, char **);
typedef struct {
  const char *version;
  const char *style;
  const char *name;
  const char *info;
  const char *author;
  union {
    lammpsplugin_factory1 *v1;
    lammpsplugin_factory2 *v2;
  } creator;
  void *handle;
} lammpsplugin_t;
typedef void (*lammpsplugin_regfunc)(lammpsplugin_t *, void *);
}

static Fix *selfprop_creator(LAMMPS *lmp, int argc, char **argv)
{
  return new FixSelfProp(lmp, argc, argv);
}

static Fix *gear3_creator(LAMMPS *lmp, int argc, char **argv)
{
  return new FixGear3(lmp, argc, argv);
}

static Fix *walls_creator(LAMMPS *lmp, int argc, char **argv)
{
  return new FixSelfPropWalls(lmp, argc, argv);
}

static Compute *contacts_creator(LAMMPS *lmp, int argc, char **argv)
{
  return new ComputeSelfPropContacts(lmp, argc, argv);
}

extern "C" void lammpsplugin_init(void *lmp, void *handle, void *regfunc)
{
  auto register_plugin = (lammpsplugin_regfunc) regfunc;
  const char *version = static_cast<LAMMPS *>(lmp)->version;
  lammpsplugin_t plugin;

  plugin.version = version;
  plugin.style = "fix";
  plugin.name = "selfprop";
  plugin.info = "constant-modulus drive along v (selfprop)";
  plugin.author = "selfprop developers";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &selfprop_creator;
  plugin.handle = handle;
  (*register_plugin)(&plugin, lmp);

  plugin.style = "fix";
  plugin.name = "gear3";
  plugin.info = "third-order Gear predictor-corrector integrator (selfprop)";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &gear3_creator;
  (*register_plugin)(&plugin, lmp);

  plugin.style = "fix";
  plugin.name = "selfprop/walls";
  plugin.info = "flat Hookean walls with linear dashpots, both axes in one pass (selfprop)";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &walls_creator;
  (*register_plugin)(&plugin, lmp);

  plugin.style = "compute";
  plugin.name = "selfprop/contacts";
  plugin.info = "elastic energy and dissipation of Hookean contacts (selfprop)";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &contacts_creator;
  (*register_plugin)(&plugin, lmp);
}
