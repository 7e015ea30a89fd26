/* kinchain's C API: the raw passes of `_ckernels` behind the latency path of FK + backward on
 * torch tensors, for the optional torch extension (`_torch_node.cpp`, built by
 * `kinchain.kinematics.torch_extension`). Exported as the capsule
 * ``kinchain.kinematics._ckernels._C_API``; a user checks `version` and `size`.
 *
 * Both passes are pure C (no Python call): they may run without the GIL. */
#ifndef KC_CKERNELS_API_H
#define KC_CKERNELS_API_H

#include <Python.h>

#define KC_API_VERSION 1
#define KC_API_CAPSULE "kinchain.kinematics._ckernels._C_API"

typedef struct {
    int version;       /* KC_API_VERSION */
    size_t size;       /* sizeof(kc_api_t) */
    /* the chain of a `prepare` capsule, with its dof and frame count; NULL with a Python
     * error set (GIL held) where it is no such capsule or outside the passes' limits */
    const void *(*chain)(PyObject *cap, Py_ssize_t *dof, Py_ssize_t *frames);
    /* poses T (rows x 16, q's dtype) of frame f (0 <= f < frames) and the record S (rows x
     * (9 + 6 dof), float64) for q (rows x dof, float32 if f32 else float64, C order): -1, or
     * the flat index of the first non-finite q entry (nothing written then) */
    Py_ssize_t (*fkgrad)(const void *chain, Py_ssize_t f, const void *q, Py_ssize_t rows, int f32, void *T,
                         double *S);
    /* ∂L/∂q (rows x dof, the dtype f32 says) from ∂L/∂T = G (rows x 16, that dtype) and S */
    void (*fkgrad_vjp)(Py_ssize_t dof, const double *S, Py_ssize_t rows, const void *G, int f32, void *out);
} kc_api_t;

#endif
