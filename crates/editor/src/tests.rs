//! The editor driven headless by egui_kittest.
