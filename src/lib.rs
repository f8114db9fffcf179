//! kestrel facade
