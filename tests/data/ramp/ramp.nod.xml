<?xml version="1.0" encoding="UTF-8"?>
<nodes>
    <node id="n0" x="0.000" y="0.000" type="priority"/>
    <node id="r0" x="60.271" y="-87.209" type="priority"/>
    <node id="n1" x="400.000" y="0.000" type="priority"/>
    <node id="n1a" x="650.000" y="0.000" type="priority"/>
    <node id="n2" x="1177.404" y="134.679" type="priority"/>
    <node id="s0" x="1170.336" y="-165.238" type="priority"/>
    <node id="n3" x="1703.943" y="422.353" type="priority"/>
    <node id="n4" x="2230.482" y="710.028" type="priority"/>
    <node id="r1" x="2061.514" y="506.004" type="priority"/>
</nodes>
