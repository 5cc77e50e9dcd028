//! Machine-readable description of every payload's C layout.
//!
//! The description is generated from the struct definitions by the `payload!` macro, so it can
//! never drift from the Rust types; the tests in `tests/layout.rs` pin every offset to numbers
//! written by hand (the C ABI contract), and `ipc-schema/README.md` is checked against the
//! Markdown rendered from this table.

/// One field of a `#[repr(C)]` payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldLayout {
    /// Field name, as in Rust and in the C/Python bindings.
    pub name: &'static str,
    /// Byte offset from the start of the struct.
    pub offset: usize,
    /// Size in bytes.
    pub size: usize,
    /// The C type a binding should declare (`int64_t`, `float`, `uint8_t[3]`, `evcatch_stamp_t`).
    pub c_type: String,
}

/// A payload type whose C layout is published for other languages.
pub trait Layout {
    /// The C struct name a binding should use (`evcatch_track_sample_t`).
    const C_NAME: &'static str;
    /// Every field, in declaration order.
    fn fields() -> Vec<FieldLayout>;
}

/// The C spelling of a field type.
pub trait CType {
    /// `int64_t`, `float`, `uint8_t[3]`, or the C name of a nested payload.
    fn c_type() -> String;
}

macro_rules! c_scalar {
    ($($t:ty => $c:literal),* $(,)?) => { $(impl CType for $t { fn c_type() -> String { $c.to_string() } })* };
}
c_scalar!(u8 => "uint8_t", u16 => "uint16_t", u32 => "uint32_t", u64 => "uint64_t",
          i8 => "int8_t", i16 => "int16_t", i32 => "int32_t", i64 => "int64_t",
          f32 => "float", f64 => "double");

impl<T: CType, const N: usize> CType for [T; N] {
    fn c_type() -> String {
        format!("{}[{N}]", T::c_type())
    }
}

/// Renders one payload's layout as a Markdown table (used for the schema README).
pub fn markdown_table<T: Layout>(type_name: &str) -> String {
    let mut out = format!(
        "### `{}` — C `{}`, size {}, align {}\n\n| offset | size | field | C type |\n|---:|---:|---|---|\n",
        type_name,
        T::C_NAME,
        size_of::<T>(),
        align_of::<T>()
    );
    for f in T::fields() {
        out.push_str(&format!(
            "| {} | {} | `{}` | `{}` |\n",
            f.offset, f.size, f.name, f.c_type
        ));
    }
    out
}

/// Declares a payload struct and, from the same tokens, its layout table, C name and iceoryx2
/// type name, so the three cannot disagree.
macro_rules! payload {
    (
        $(#[$meta:meta])*
        pub struct $name:ident as $c_name:literal, $type_name:literal {
            $( $(#[$fmeta:meta])* pub $field:ident : $ty:ty ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Default, iceoryx2::prelude::ZeroCopySend)]
        #[type_name($type_name)]
        #[repr(C)]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $ty, )*
        }

        impl $crate::layout::Layout for $name {
            const C_NAME: &'static str = $c_name;
            fn fields() -> Vec<$crate::layout::FieldLayout> {
                vec![$( $crate::layout::FieldLayout {
                    name: stringify!($field),
                    offset: core::mem::offset_of!($name, $field),
                    size: size_of::<$ty>(),
                    c_type: <$ty as $crate::layout::CType>::c_type(),
                } ),*]
            }
        }

        impl $crate::layout::CType for $name {
            fn c_type() -> String { $c_name.to_string() }
        }
    };
}
pub(crate) use payload;
