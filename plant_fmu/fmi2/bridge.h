/* Interface between the plant FMU's C wrapper (fmi2.c) and its Python bridge (bridge.c).
 * fmi2.c resolves these with dlsym; the typedefs below are their types. */
#ifndef EPPLANT_BRIDGE_H
#define EPPLANT_BRIDGE_H

#include <stddef.h>

/* The float64 arrays of one plant, owned by its Python object (held while the instance lives). */
typedef struct {
    double *x;      /* state [N_STATES] */
    double *prm;    /* packed parameters [N_PRM]: parameters in value order, then derived ones */
    double *ug;     /* flow table: spool grid [nu] */
    long long nu;
    double *rg;     /* pressure-ratio grid [nr] */
    long long nr;
    double *coef;   /* Hermite node data [2][4][nu][nr] */
    double p_ref;   /* table reference upstream state, Pa and K */
    double T_ref;
    double *work;   /* RK4 scratch [6][N_STATES] */
    double *out;    /* outputs [N_OUT] */
} epb_plant;

/* Start an interpreter if the process has none. 0 on success, else -1 with err. */
typedef int epb_start_fn(const char *python_executable, char *err, size_t n);
/* Import the FMU's Python part through its boot module; kernel <- the step kernel's address.
 * Returns a new reference to the kernel module, or NULL with err. */
typedef void *epb_load_fn(const char *resources, const char *boot_module, const long layout[4],
                          void **kernel, char *err, size_t n);
/* A plant for parameter values: a new reference to the plant object, or NULL with err. */
typedef void *epb_new_plant_fn(void *module, const double *values, int count, epb_plant *out,
                               char *err, size_t n);
/* 0 if the parameter values make physical sense, else -1 with err naming the parameter. */
typedef int epb_validate_fn(void *module, const double *values, int count, char *err, size_t n);
/* Drop a reference returned by epb_load or epb_new_plant. */
typedef void epb_release_fn(void *object);

/* The step kernel (plant_fmu/fmu_kernel.py step_kernel): returns the number of RK4 sub-steps. */
typedef int epb_kernel_fn(double *x, double u_P, double u_N, double h, double *prm, double *ug,
                          long long nu, double *rg, long long nr, double *coef, double p_ref,
                          double T_ref, double *work, double *out);

#endif
