// kinchain's optional torch extension: FK with a gradient of a few configurations (the latency
// case) as one native autograd node. Built on the user's machine against the installed torch by
// `kinchain.kinematics.torch_extension` (`kinchain torch-extension build`), loaded by
// `kinchain.kinematics._torch` when present; without it the same kernels serve the call through a
// Python `torch.autograd.Function` (`_PoseOne`), with the same numbers, bit for bit.
//
// Why native: at batch 1 the cost of FK + backward is torch's, not the kinematics' (~1 µs): a
// Python-defined node costs ~25 µs a call in torch's machinery (the class look-ups of
// `Function.apply`, the engine taking the GIL to call Python in the backward), a native node
// ~12 µs (bench/RESULTS.md, issue 24).
//
// The math is not here: both passes are the C kernels' own (`_ckernels_api.h`), called through
// the capsule `kinchain.kinematics._ckernels._C_API`. The backward needs no GIL.
#include <Python.h>

#include <ATen/core/grad_mode.h>
#include <ATen/ops/empty.h>
#include <torch/csrc/Exceptions.h>
#include <torch/csrc/autograd/function.h>
#include <torch/csrc/autograd/functions/utils.h>
#include <torch/csrc/autograd/python_variable.h>

#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "_ckernels_api.h"

namespace {

const kc_api_t* api = nullptr;  // the C kernels' API (set by init)
PyObject* error_type = nullptr;  // kinchain.KinchainError (set by init)

const char* const kSecondOrder =
    "second derivatives (create_graph=True) through kinchain's compiled CPU path are not "
    "available; pass backend='numpy' to fk / fk_all / jacobian for the array-API path, "
    "which autograd differentiates to any order";

// The backward of the poses T(q) of one frame: ∂L/∂q from ∂L/∂T and the record S of the
// forward pass (R and the world-aligned Jacobian per configuration; see `fkgrad_vjp`).
struct FkPoseBackward : public torch::autograd::Node {
  std::vector<double> S;         // (rows, 9 + 6 dof), row-major
  std::vector<int64_t> q_shape;  // (..., dof)
  Py_ssize_t dof = 0, rows = 0;
  bool f32 = false;

  std::string name() const override { return "kinchain::FkPoseBackward"; }

  torch::autograd::variable_list apply(torch::autograd::variable_list&& grads) override {
    // The engine enables grad mode in a backward only for create_graph=True: this backward is
    // not itself differentiable, and a gradient without a graph would be taken for a constant.
    if (at::GradMode::is_enabled()) {
      PyGILState_STATE gil = PyGILState_Ensure();
      PyErr_SetString(error_type, kSecondOrder);
      python_error err;
      err.persist();
      PyGILState_Release(gil);
      throw err;
    }
    const at::Tensor& G0 = grads[0];
    if (!G0.defined()) return {at::Tensor()};
    const at::ScalarType dt = f32 ? at::kFloat : at::kDouble;
    at::Tensor G = G0;
    // the common case (a dense contiguous gradient of T's dtype on the CPU) without a copy;
    // anything else becomes that first
    if (!(G.layout() == c10::kStrided && G.device().is_cpu() && G.scalar_type() == dt && !G.is_neg() &&
          G.is_contiguous())) {
      if (G.layout() != c10::kStrided) G = G.to_dense();
      if (G.is_neg()) G = G.resolve_neg();
      G = G.to(c10::Device(c10::kCPU), dt).contiguous();
    }
    TORCH_CHECK(G.numel() == 16 * rows, "kinchain: the gradient of the poses has ", G.numel(),
                " elements, expected ", 16 * rows);
    at::Tensor out = at::empty(q_shape, G.options());
    api->fkgrad_vjp(dof, S.data(), rows, G.const_data_ptr(), f32 ? 1 : 0, out.mutable_data_ptr());
    return {out};
  }
};

bool plain_cpu(const at::Tensor& q) {
  // a functorch wrapper, a tensor with a Python dispatch mode, a functional or zero tensor: not
  // memory that this pass may read (the Python path handles them)
  const c10::DispatchKeySet ks = q.key_set();
  return !(ks.has(c10::DispatchKey::FuncTorchGradWrapper) || ks.has(c10::DispatchKey::FuncTorchBatched) ||
           ks.has(c10::DispatchKey::Functionalize) || ks.has(c10::DispatchKey::Python) ||
           ks.has(c10::DispatchKey::ZeroTensor) || ks.has(c10::DispatchKey::Conjugate) ||
           ks.has(c10::DispatchKey::Negative) || q.is_nested());
}

// fk(cap, frame, q, limit) -> T in q's graph; None where this pass does not serve q (not a plain
// dense C-contiguous float32/float64 CPU tensor that requires grad in grad mode, not (..., dof),
// or limit elements or more); or the flat index (int) of its first non-finite entry.
PyObject* fk(PyObject*, PyObject* const* args, Py_ssize_t nargs) {
  HANDLE_TH_ERRORS
  if (nargs != 4) {
    PyErr_SetString(PyExc_TypeError, "fk expects (chain, frame, q, limit)");
    return nullptr;
  }
  if (!api) {
    PyErr_SetString(PyExc_RuntimeError, "kinchain torch extension: init() was not called");
    return nullptr;
  }
  PyObject* qo = args[2];
  if (!THPVariable_CheckExact(qo)) Py_RETURN_NONE;  // a subclass may mean something else
  const Py_ssize_t f = PyLong_AsSsize_t(args[1]);
  const Py_ssize_t limit = PyLong_AsSsize_t(args[3]);
  if (PyErr_Occurred()) return nullptr;
  Py_ssize_t dof = 0, frames = 0;
  const void* chain = api->chain(args[0], &dof, &frames);
  if (!chain) return nullptr;
  if (f < 0 || f >= frames) {
    PyErr_SetString(PyExc_ValueError, "fk: frame index out of range");
    return nullptr;
  }
  const at::Tensor& q = THPVariable_Unpack(qo);
  const at::ScalarType st = q.scalar_type();
  if (!at::GradMode::is_enabled() || !q.requires_grad() || (st != at::kDouble && st != at::kFloat) ||
      q.layout() != c10::kStrided || !q.device().is_cpu() || q.dim() < 1 || q.size(-1) != dof ||
      q.numel() >= limit || !plain_cpu(q) || !q.is_contiguous())
    Py_RETURN_NONE;
  const bool f32 = st == at::kFloat;
  const Py_ssize_t rows = q.numel() / dof;
  std::vector<int64_t> t_shape(q.sizes().begin(), q.sizes().end() - 1);
  t_shape.push_back(4);
  t_shape.push_back(4);
  at::Tensor T = at::empty(t_shape, q.options().requires_grad(false));
  // the node before the pass: it holds the record the pass writes
  auto node = c10::make_intrusive<FkPoseBackward>();
  node->S.resize(static_cast<size_t>(rows * (9 + 6 * dof)));
  const Py_ssize_t bad =
      api->fkgrad(chain, f, q.const_data_ptr(), rows, f32 ? 1 : 0, T.mutable_data_ptr(), node->S.data());
  if (bad >= 0) return PyLong_FromSsize_t(bad);
  node->q_shape = q.sizes().vec();
  node->dof = dof;
  node->rows = rows;
  node->f32 = f32;
  node->set_next_edges(torch::autograd::collect_next_edges(q));
  torch::autograd::set_history(T, node);
  return THPVariable_Wrap(std::move(T));
  END_HANDLE_TH_ERRORS
}

// init(error_type): kinchain's error class for the backward's refusal, and the C kernels' API.
PyObject* init(PyObject*, PyObject* err) {
  if (!PyType_Check(err) || !PyType_IsSubtype((PyTypeObject*)err, (PyTypeObject*)PyExc_Exception)) {
    PyErr_SetString(PyExc_TypeError, "init expects an exception class");
    return nullptr;
  }
  const auto* a = static_cast<const kc_api_t*>(PyCapsule_Import(KC_API_CAPSULE, 0));
  if (!a) return nullptr;
  if (a->version != KC_API_VERSION || a->size != sizeof(kc_api_t)) {
    PyErr_SetString(PyExc_ImportError, "kinchain torch extension: built for another version of the C kernels");
    return nullptr;
  }
  Py_INCREF(err);
  Py_XSETREF(error_type, err);
  api = a;
  Py_RETURN_NONE;
}

PyMethodDef methods[] = {
    {"fk", (PyCFunction)(void (*)(void))fk, METH_FASTCALL,
     "fk(chain, frame, q, limit) -> poses in q's graph, None (not served here) or the index of a non-finite q"},
    {"init", (PyCFunction)init, METH_O, "init(error_type) -> None"},
    {nullptr, nullptr, 0, nullptr}};

PyModuleDef moddef = {PyModuleDef_HEAD_INIT, "_torch_node", "kinchain's native autograd node (optional)", -1,
                      methods};

}  // namespace

PyMODINIT_FUNC PyInit__torch_node(void) { return PyModule_Create(&moddef); }
