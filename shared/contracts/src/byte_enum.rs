//! Enums that travel as one byte. A payload carries an enum as `u8` (any bit
//! pattern is a `u8`, not every one is an enum), and the byte is decoded with
//! `TryFrom<u8>`: a byte that names no value is an error, never a default.
//! [`byte_enum!`] writes the decoding from the declaration itself, so a new
//! value cannot be declared and forgotten in its decoder.
//!
//! A macro of ours rather than a derive crate (num_enum, strum): it is thirty
//! lines and keeps the contracts crate at iceoryx2 and serde, with no
//! proc-macro build in every process.

/// A byte that names no value of the enum `E` (the error of `E::try_from`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Unknown<E> {
    pub byte: u8,
    _enum: std::marker::PhantomData<fn() -> E>,
}

impl<E> Unknown<E> {
    pub const fn new(byte: u8) -> Self {
        Self {
            byte,
            _enum: std::marker::PhantomData,
        }
    }
}

impl<E> std::fmt::Display for Unknown<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = std::any::type_name::<E>();
        let name = name.rsplit("::").next().unwrap_or(name);
        write!(f, "byte {} names no {name}", self.byte)
    }
}

impl<E: std::fmt::Debug> std::error::Error for Unknown<E> {}

/// Declares a `#[repr(u8)]` enum with its byte and label per value, and
/// writes `TryFrom<u8>` (unknown byte: [`Unknown`]), `From<Enum> for u8`,
/// serde as the byte (an unknown one is a decoding error),
/// `ALL` (every value in declaration order), `label()` and `label_of(byte)`
/// (a display label for a byte, "?" for an unknown one).
macro_rules! byte_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident {
            $(
                $(#[$vmeta:meta])*
                $variant:ident = $byte:literal => $label:literal
            ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[repr(u8)]
        $vis enum $name {
            $(
                $(#[$vmeta])*
                $variant = $byte,
            )+
        }

        impl TryFrom<u8> for $name {
            type Error = $crate::Unknown<$name>;
            fn try_from(byte: u8) -> Result<Self, Self::Error> {
                match byte {
                    $($byte => Ok(Self::$variant),)+
                    _ => Err($crate::Unknown::new(byte)),
                }
            }
        }

        impl From<$name> for u8 {
            fn from(v: $name) -> u8 {
                v as u8
            }
        }

        // As its byte, and decoded like a payload's: a byte that names no
        // value is an error (a checkpoint that holds one is refused).
        impl serde::Serialize for $name {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_u8(*self as u8)
            }
        }

        impl<'de> serde::Deserialize<'de> for $name {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let byte = <u8 as serde::Deserialize>::deserialize(d)?;
                Self::try_from(byte).map_err(serde::de::Error::custom)
            }
        }

        impl $name {
            /// Every value, in the order of its declaration.
            pub const ALL: [$name; [$($byte),+].len()] = [$(Self::$variant),+];

            pub const fn label(self) -> &'static str {
                match self {
                    $(Self::$variant => $label,)+
                }
            }

            /// The label of a byte as read from a payload; "?" for one that
            /// names no value (for display only: logic decodes with
            /// `try_from` and decides what an unknown byte means).
            pub fn label_of(byte: u8) -> &'static str {
                Self::try_from(byte).map_or("?", Self::label)
            }
        }
    };
}
