/* lmpc_daqp.c: DAQP without allocation in the control step.
 *
 * CasADi's generated DAQP call runs setup_daqp (which allocates the workspace with
 * malloc), solves, and frees the workspace, at every QP. The generated file is patched
 * (lmpc_casadi.c, marked "auv-lmpc:") to call lmpc_daqp_setup instead and not to free:
 * the first call, made by lmpc_init, is DAQP's own setup_daqp; every later call refills
 * the same workspace with the steps setup_daqp performs after allocating (DAQP 0.5:
 * reset the working set, unit scaling of the simple bounds, update_ldp, activate the
 * equality constraints), so each QP is solved from the same cold start as in Python.
 * The refill builds DAQP's M = A R^-1 without the products of A's zero entries
 * (lmpc_update_M; a rate row has two): the same M, bit for bit, for a fraction of the work.
 */
#include "lmpc_daqp.h"
#include <daqp/utils.h>
#include <daqp/constants.h>
#include <daqp/auxiliary.h>

int lmpc_daqp_may_allocate = 1;
int lmpc_daqp_iter_limit = 0;
static DAQPWorkspace* lmpc_daqp_work = 0;

/* DAQP's update_M (utils.c) for a non-diagonal H, with the products of A's zero entries
 * skipped: the rate rows have two non-zeros each. Every non-zero product is added in
 * DAQP's order and adding an exact zero changes no sum, so M is DAQP's own M. */
static void lmpc_update_M(DAQPWorkspace* work, const int mask) {
    int i, j, k, disp, disp2;
    const int n = NX;
    const int mA = N_CONSTR - N_SIMPLE;
    if (work->Rinv == NULL || !(mask & UPDATE_Rinv)) {
        update_M(work, mask);
        return;
    }
    for (k = 0, disp2 = n * mA - 1; k < mA; k++, disp2 -= n) {
        disp = ARSUM(n);
        for (j = 0; j < n; ++j) {
            const c_float a = work->qp->A[disp2 - j];
            if (a == 0) {
                disp -= j;
                work->M[disp2 - j] = work->Rinv[--disp] * a;
                continue;
            }
            for (i = 0; i < j; ++i) work->M[disp2 - i] += work->Rinv[--disp] * a;
            work->M[disp2 - j] = work->Rinv[--disp] * a;
        }
    }
    reset_daqp_workspace(work);
}

/* DAQP 0.5's update_ldp (utils.c, built without SOFT_WEIGHTS and DAQP_ASSUME_VALID) with
 * lmpc_update_M in place of update_M. */
static int lmpc_update_ldp(const int mask, DAQPWorkspace* work) {
    int i, error_flag;
    if (mask & UPDATE_sense) {
        if (work->qp->sense == NULL)
            for (i = 0; i < N_CONSTR; i++) work->sense[i] = 0;
        else
            for (i = 0; i < N_CONSTR; i++) work->sense[i] = work->qp->sense[i];
    }
    if (mask & UPDATE_Rinv) {
        error_flag = update_Rinv(work);
        if (error_flag < 0) return error_flag;
    }
    if (mask & UPDATE_Rinv || mask & UPDATE_M) {
        lmpc_update_M(work, mask);
        normalize_M(work);
    }
    if (mask & UPDATE_Rinv || mask & UPDATE_v) update_v(work->qp->f, work, mask);
    if (mask & UPDATE_Rinv) normalize_Rinv(work);
    if (mask & UPDATE_Rinv || mask & UPDATE_M || mask & UPDATE_v || mask & UPDATE_d) {
        c_float diff;
        for (i = 0; i < N_CONSTR; i++) {
            if (IS_IMMUTABLE(i)) continue;
            diff = work->qp->bupper[i] - work->qp->blower[i];
            if (diff < -work->settings->primal_tol) return EXIT_INFEASIBLE;
            else if (diff < work->settings->zero_tol) work->sense[i] |= ACTIVE + IMMUTABLE;
        }
        update_d(work);
    }
    return 0;
}

int lmpc_daqp_setup(DAQPProblem* qp, DAQPWorkspace* work, c_float* setup_time) {
    int i, flag, mask;
    if (lmpc_daqp_work != work || work->sense == 0) {
        if (!lmpc_daqp_may_allocate) return EXIT_INFEASIBLE; /* never malloc in a step */
        flag = setup_daqp(qp, work, setup_time);
        if (flag >= 0) {
            lmpc_daqp_work = work;
            lmpc_daqp_may_allocate = 0;
        }
        return flag;
    }
    work->qp = qp;
    reset_daqp_workspace(work);
    for (i = 0; i < qp->ms; i++) work->scaling[i] = 1;
    mask = UPDATE_M + UPDATE_d + UPDATE_sense;
    if (qp->H != 0) mask += UPDATE_Rinv;
    if (qp->f != 0) mask += UPDATE_v;
    flag = lmpc_update_ldp(mask, work);
    if (flag < 0) return flag;
    return activate_constraints(work);
}

void lmpc_daqp_settings(DAQPSettings* settings) {
    if (lmpc_daqp_iter_limit > 0) settings->iter_limit = lmpc_daqp_iter_limit;
    if (lmpc_daqp_iter_limit < 0) settings->iter_limit = 0;
}

int lmpc_daqp_ready(void) { return lmpc_daqp_work != 0; }
