/* HairpinBender: state and physics of a rotary draw bending machine for rectangular
 * (rounded-edge) copper wire. Everything that is an equation lives in model.c; the FMI glue
 * (fmi2_glue.c) only dispatches to the functions declared here.
 *
 * Units: mm, deg, GPa, MPa, N*m (_nm), s. Stresses inside the physics are MPa, moments N*mm.
 */
#ifndef HAIRPIN_MODEL_H
#define HAIRPIN_MODEL_H

#include <stddef.h>

/* Value references (unique over all types; the same numbers are in modelDescription.xml). */
enum {
    /* Real parameters */
    VR_WIRE_WIDTH_MM = 1,
    VR_WIRE_HEIGHT_MM = 2,
    VR_WIRE_EDGE_RADIUS_MM = 3,
    VR_COATING_MM = 4,
    VR_YOUNGS_MODULUS_GPA = 5,
    VR_SWIFT_K_MPA = 6,
    VR_SWIFT_EPS0 = 7,
    VR_SWIFT_N = 8,
    VR_HEAD_COMPLIANCE_DEG_PER_NM = 9,
    VR_DIE_HOME_OFFSET_DEG = 10,
    VR_CLAMP_SLIP_DEG_PER_NM = 11,
    VR_PART_SCATTER = 12,
    VR_FREE_LENGTH_MM = 13,
    VR_FEED_SPEED_MM_PER_S = 14,
    VR_ROTATION_SPEED_DEG_PER_S = 15,
    VR_DIE_SPEED_DEG_PER_S = 16,
    VR_DIE_RETURN_SPEED_DEG_PER_S = 17,
    VR_UNLOAD_TIME_S = 18,
    /* Integer parameters */
    VR_SEED = 30,
    VR_PART_INDEX = 31,
    /* Boolean parameter */
    VR_MACHINE_IDEAL = 40,
    /* Real inputs */
    VR_FEED_MM = 50,
    VR_ROTATION_DEG = 51,
    VR_BEND_DEG = 52,
    VR_DIE_RADIUS_MM = 53,
    /* Integer input */
    VR_BEND_AXIS = 60,
    /* Boolean input */
    VR_START = 70,
    /* outputs */
    VR_BUSY = 80,            /* Boolean */
    VR_OPS_DONE = 81,        /* Integer */
    VR_PHASE = 82,           /* Integer: 0 idle, 1 feed, 2 rotate, 3 bend, 4 unload, 5 die return */
    VR_DIE_ANGLE_DEG = 90,
    VR_MOMENT_NM = 91,
    VR_FINAL_ANGLE_DEG = 92,
    VR_SPRINGBACK_DEG = 93,
    VR_FINAL_RADIUS_MM = 94,
    VR_CYCLE_TIME_S = 95,
    VR_PEAK_MOMENT_NM = 96,
    VR_LOADED_ANGLE_DEG = 97,
    VR_PART_YOUNGS_MODULUS_GPA = 98,
    VR_PART_SWIFT_K_MPA = 99
};

/* Log levels the model uses (numerically equal to fmi2Status). */
enum { MODEL_OK = 0, MODEL_WARNING = 1, MODEL_ERROR = 3 };

typedef void (*model_log_fn)(void *env, int status, const char *category, const char *message);

/* Result of one bend, computed when the operation starts. */
typedef struct {
    double rho_mm;            /* centerline radius under load */
    double moment_nmm;        /* bending moment of the fully developed bend, N*mm */
    double inertia_mm4;       /* second moment of area about the bending axis */
    double loaded_arc_deg;    /* arc angle wrapped around the die under load */
    double final_angle_deg;   /* angle of the part after unloading */
    double final_radius_mm;   /* centerline radius after unloading (arc length kept) */
} BendResult;

typedef struct {
    /* parameters */
    double wire_width_mm, wire_height_mm, wire_edge_radius_mm, coating_mm;
    double youngs_modulus_gpa, swift_k_mpa, swift_eps0, swift_n;
    double head_compliance_deg_per_nm, die_home_offset_deg, clamp_slip_deg_per_nm;
    double part_scatter, free_length_mm;
    double feed_speed_mm_per_s, rotation_speed_deg_per_s, die_speed_deg_per_s;
    double die_return_speed_deg_per_s, unload_time_s;
    int seed, part_index, machine_ideal;
    /* inputs */
    double feed_mm, rotation_deg, bend_deg, die_radius_mm;
    int bend_axis, start;
    /* outputs */
    int busy, ops_done, phase;
    double die_angle_deg, moment_nm, final_angle_deg, springback_deg, final_radius_mm;
    double cycle_time_s, peak_moment_nm, loaded_angle_deg;
    double part_youngs_modulus_gpa, part_swift_k_mpa;   /* E and K of this part (scatter) */
    /* internal state */
    double time_s;
    int start_prev;
    double op_start_s;                 /* time the running operation started */
    double op_t_feed, op_t_rotate, op_t_bend, op_t_unload, op_t_return; /* phase durations */
    double op_bend_deg, op_moment_nm;  /* latched command and full moment of the running op */
    BendResult op_result;
    /* logging (set by the glue) */
    model_log_fn log;
    void *log_env;
} Model;

void model_defaults(Model *m);

int model_set_real(Model *m, unsigned vr, double value);
int model_get_real(const Model *m, unsigned vr, double *value);
int model_set_integer(Model *m, unsigned vr, int value);
int model_get_integer(const Model *m, unsigned vr, int *value);
int model_set_boolean(Model *m, unsigned vr, int value);
int model_get_boolean(const Model *m, unsigned vr, int *value);

/* Check the parameters and draw this part's material scatter; MODEL_ERROR with a log line. */
int model_initialize(Model *m);

/* Advance from time t by h; a rising edge of `start` begins one bending operation. */
int model_do_step(Model *m, double t, double h);

/* Pure physics, exposed for tests of the C code (no machine effects, no state). */
int section_moment(double width_mm, double height_mm, double edge_radius_mm, double e_mpa,
                   double k_mpa, double eps0, double n, double rho_mm,
                   double *moment_nmm, double *inertia_mm4);

#endif
