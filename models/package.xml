<?xml version="1.0"?>
<package format="2">
  <name>tanview_models</name>
  <version>0.1.0</version>
  <description>Models for tanview_drake: the PUMA 560 arm.</description>
  <maintainer email="tanview@localhost">tanview_drake</maintainer>
  <license>BSD-3-Clause</license>
</package>
