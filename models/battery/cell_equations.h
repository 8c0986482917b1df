/* The equations of one cell, Sattarzadeh et al., Eqs. (1)-(7): the one source of the
 * cell physics of the Battery plant (battery.c) and of every cell of the pack plant
 * (models/pack/pack.c), so that a pack cell and Battery.fmu compute the same doubles.
 *
 * Needs SOC_TABLE, OCV_TABLE, MU_TABLE and TABLE_LEN (model_config.h, generated from
 * the cell file). Current I > 0 discharges, I < 0 charges. */
#ifndef CELL_EQUATIONS_H
#define CELL_EQUATIONS_H

#include <math.h>

/* Linear interpolation in the tables over the evenly spaced SOC grid SOC_TABLE: the
 * interval k and the weight w of soc (clamped to the table range [0, 1]); 0 for NaN. */
static inline int soc_table_position(double soc, double *w) {
    const double step = SOC_TABLE[1] - SOC_TABLE[0];
    double s = soc < SOC_TABLE[0] ? SOC_TABLE[0] : soc;
    int k;
    /* NaN passes both clamps; casting it to int is undefined behaviour */
    if (isnan(soc)) {
        *w = NAN;
        return 0;
    }
    if (s > SOC_TABLE[TABLE_LEN - 1]) s = SOC_TABLE[TABLE_LEN - 1];
    k = (int)((s - SOC_TABLE[0]) / step);
    if (k > TABLE_LEN - 2) k = TABLE_LEN - 2;
    *w = (s - SOC_TABLE[k]) / step;
    return k;
}

static inline double soc_table_value(const double *table, int k, double w) {
    return table[k] + w * (table[k + 1] - table[k]);
}

/* Parameters of one cell. */
typedef struct {
    double tau_RC;     /* R1*C1 [s] */
    double C1;         /* [F] */
    double mcp;        /* heat capacity m*c_p [J/K] */
    double hA;         /* heat-transfer conductance to the coolant h*A [W/K] */
    double K_theta[5]; /* Eq. (5) */
    double K_R[5];     /* Eq. (6) */
    int aging;         /* 1: theta and R follow Eqs. (5)-(6); 0: their derivatives are 0 */
} CellParameters;

/* States x = [SOC, V_c, T, theta, R] and inputs of one cell. */
typedef struct {
    double soc, v_c, T, theta, R;
} CellState;

typedef struct {
    double I;      /* cell current [A], > 0 discharge */
    double T_inf;  /* coolant temperature [K] */
    double f;      /* thermal-fault heat [W], Eq. (7) */
    double q_in;   /* other heat into the cell [W] (the pack: conduction from neighbours) */
    double dod;    /* depth of discharge seen by Eqs. (5)-(6) */
} CellInputs;

/* Algebraic outputs and state derivatives. */
typedef struct {
    double ocv, mu, v_t;          /* OCV(SOC) [V], dOCV/dT [V/K], Eq. (3) [V] */
    double q_irr, q_rev, q_cool;  /* heat [W] */
    double der_soc, der_v_c, der_T, der_theta, der_R;
} CellOutputs;

/* OCV(SOC) and the entropic coefficient mu(SOC) from the cell tables (one position in
 * the grid for both; NaN for a NaN SOC). */
static inline void cell_ocv(double soc, double *ocv, double *mu) {
    double w;
    const int k = soc_table_position(soc, &w);
    *ocv = soc_table_value(OCV_TABLE, k, w);
    *mu = soc_table_value(MU_TABLE, k, w);
}

/* Eqs. (1)-(7) for a cell whose OCV and mu are known (cell_ocv). */
static inline void cell_equations(const CellParameters *p, const CellState *x,
                                  const CellInputs *u, double ocv, double mu, CellOutputs *y) {
    const double I = u->I, T = x->T;
    y->ocv = ocv;
    y->mu = mu;
    y->v_t = ocv - x->v_c - I * x->R;          /* Eq. (3) */
    y->q_irr = I * (ocv - y->v_t);             /* = I*V_c + I^2*R */
    y->q_rev = -I * T * mu;                    /* entropic heat, Eq. (4) */
    y->q_cool = p->hA * (T - u->T_inf);
    y->der_soc = -x->theta * I;                             /* Eq. (1) */
    y->der_v_c = -x->v_c / p->tau_RC + I / p->C1;           /* Eq. (2) */
    y->der_T = (-y->q_cool + y->q_irr + y->q_rev + u->f + u->q_in) / p->mcp; /* Eqs. (4), (7) */
    if (p->aging) {
        y->der_theta = p->K_theta[0] * x->theta + p->K_theta[1] * x->soc + p->K_theta[2] * T +
                       p->K_theta[3] * I + p->K_theta[4] * u->dod;   /* Eq. (5) */
        y->der_R = p->K_R[0] * x->R + p->K_R[1] * x->soc + p->K_R[2] * T + p->K_R[3] * I +
                   p->K_R[4] * u->dod;                             /* Eq. (6) */
    } else {
        y->der_theta = 0.0;
        y->der_R = 0.0;
    }
}

#endif
