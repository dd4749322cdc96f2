//! `certinit._core.RelativePoseSettings` and `certinit._core.CameraPoseSettings`: the engine's
//! [`RelativePoseSettings`] and [`CameraPoseSettings`] as frozen Python classes. Built from keywords over the engine's
//! defaults and checked by the engine's `validate` when built, so that no invalid one exists; `replace(**changes)`
//! gives a checked copy; `as_dict()` the settings by name, in the order of the typed wrapper's keywords (a
//! certificate's `settings`). Python reads every default from `RelativePoseSettings()` / `CameraPoseSettings()`.

use super::InputError;
use crate::abspose::{BoundOrder, CameraPoseSettings};
use crate::bnb::SettingsError;
use crate::relpose::settings::{Mode, RelativePoseSettings};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use std::convert::Infallible;

/// A setting that is one of a few names (`from_name` / `name`) crosses to and from Python as its name.
macro_rules! by_name {
    ($($t:ty),*) => {$(
        impl<'py> FromPyObject<'py> for $t {
            fn extract_bound(ob: &Bound<'py, PyAny>) -> PyResult<Self> {
                <$t>::from_name(&ob.extract::<String>()?).map_err(input_error)
            }
        }

        impl<'py> IntoPyObject<'py> for $t {
            type Target = PyString;
            type Output = Bound<'py, PyString>;
            type Error = Infallible;

            fn into_pyobject(self, py: Python<'py>) -> Result<Self::Output, Self::Error> {
                Ok(PyString::new(py, self.name()))
            }
        }
    )*};
}

by_name!(Mode, BoundOrder);

/// A setting out of its range, as the `InputError` Python catches.
pub(crate) fn input_error(e: SettingsError) -> PyErr {
    InputError::new_err(e.0)
}

/// A class, its keywords, getters and `as_dict` from one list of the engine struct's fields (name: type; every type
/// converts to and from Python), and the class's own methods (`extra`).
macro_rules! settings_class {
    (
        $py_type:ident, $py_name:literal, $inner:ident, $module:ident,
        fields { $($field:ident: $ty:ty),* $(,)? }
        extra { $($extra:tt)* }
    ) => {
        mod $module {
            use super::*;

            #[doc = concat!("The engine's `", stringify!($inner), "`, frozen and checked (radians `_rad`, degrees `_deg`, ",
                            "seconds `_s`); `", $py_name, "()` holds the defaults.")]
            #[pyclass(frozen, name = $py_name, module = "certinit._core")]
            #[derive(Clone)]
            pub struct $py_type {
                pub(crate) inner: $inner,
            }

            /// Set one field from a Python value; an unknown name or a value of the wrong type is an `InputError`.
            fn set_field(s: &mut $inner, name: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
                match name {
                    $(stringify!($field) => {
                        s.$field = value.extract::<$ty>().map_err(|e| {
                            // a name the engine rejected says so itself; a wrong type gets the setting's name
                            if e.is_instance_of::<InputError>(value.py()) {
                                e
                            } else {
                                InputError::new_err(format!("{name}: {e}"))
                            }
                        })?;
                    })*
                    _ => return Err(InputError::new_err(format!("{} has no setting {name:?}", $py_name))),
                }
                Ok(())
            }

            /// Fails to compile when the engine struct has a field the list above leaves out.
            #[allow(dead_code)]
            fn every_field_is_listed(s: $inner) {
                let $inner { $($field: _),* } = s;
            }

            /// The names of the settings, in the order of the engine struct's fields.
            const NAMES: &[&str] = &[$(stringify!($field)),*];

            impl $py_type {
                fn with(mut inner: $inner, changes: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
                    if let Some(changes) = changes {
                        for (k, v) in changes.iter() {
                            set_field(&mut inner, &k.extract::<String>()?, &v)?;
                        }
                    }
                    inner.validate().map_err(input_error)?;
                    Ok($py_type { inner })
                }
            }

            #[pymethods]
            impl $py_type {
                /// The engine's defaults, with the given settings instead (keywords by name); checked.
                #[new]
                #[pyo3(signature = (**settings))]
                fn new(settings: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
                    Self::with($inner::default(), settings)
                }

                /// A copy with the given settings changed; checked.
                #[pyo3(signature = (**changes))]
                fn replace(&self, changes: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
                    Self::with(self.inner.clone(), changes)
                }

                /// Every setting by name (a new dict, in the order of the typed wrapper's keywords).
                fn as_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
                    let d = PyDict::new(py);
                    $(d.set_item(stringify!($field), self.inner.$field)?;)*
                    Ok(d)
                }

                /// The names of the settings, in order.
                #[staticmethod]
                fn names() -> Vec<&'static str> {
                    NAMES.to_vec()
                }

                fn __eq__(&self, other: &Self) -> bool {
                    self.inner == other.inner
                }

                fn __hash__(&self) -> u64 {
                    use std::hash::{Hash, Hasher};
                    let mut h = std::collections::hash_map::DefaultHasher::new();
                    format!("{:?}", self.inner).hash(&mut h);
                    h.finish()
                }

                fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
                    let mut parts = Vec::new();
                    $(parts.push(format!(
                        "{}={}", stringify!($field), self.inner.$field.into_pyobject(py)?.repr()?
                    ));)*
                    Ok(format!("{}({})", $py_name, parts.join(", ")))
                }

                $(
                    #[getter]
                    fn $field(&self) -> $ty {
                        self.inner.$field
                    }
                )*

                $($extra)*
            }
        }
        pub use $module::$py_type;
    };
}

settings_class!(
    PyRelativePoseSettings, "RelativePoseSettings", RelativePoseSettings, relative_pose,
    fields {
        gap_tol: f64,
        gap_abs: f64,
        time_limit_s: f64,
        mode: Mode,
        max_cubes: Option<u64>,
        max_alive_cubes: usize,
        max_error_rad: Option<f64>,
        region_factor: f64,
        max_rotation_extent_deg: f64,
        max_translation_extent_deg: f64,
        stop_if_ambiguous: bool,
        resolution_rad: Option<f64>,
        bound_extents: bool,
        rotation_extent_cap_deg: f64,
        translation_extent_cap_deg: f64,
        extent_time_limit_s: Option<f64>,
        extent_max_cubes: Option<u64>,
        max_outliers: Option<u64>,
    }
    extra {
        /// Is an upper bound (radians) above τ (`max_error_rad`)? False without τ, True for NaN: the one
        /// decision the engine (no extent stage above τ) and the runner (no geometry written) share.
        fn above_max_error(&self, upper_bound_rad: f64) -> bool {
            self.inner.above_max_error(upper_bound_rad)
        }
    }
);

settings_class!(
    PyCameraPoseSettings, "CameraPoseSettings", CameraPoseSettings, camera_pose,
    fields {
        gap_tol: f64,
        gap_abs: f64,
        time_limit_s: f64,
        bound: BoundOrder,
        max_cubes: Option<u64>,
    }
    extra {}
);

/// Register the classes.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRelativePoseSettings>()?;
    m.add_class::<PyCameraPoseSettings>()
}
